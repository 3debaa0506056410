"""pytest hooks of the benchmark suite (self-contained: nothing from tests/conftest.py)."""

import re

import kinred_rs as kr


def pytest_benchmark_update_machine_info(config, machine_info):
    """Record which kinred and which simulator model made the benchmark signal."""
    first = kr.simulate("foam", "tap", 0.01, seed=0).header[0]
    model = re.search(r"simulator model v\d+", first)
    machine_info["kinred"] = {
        "version": kr.__version__,
        "signal": "foam/tap, 60 s at 1 kHz, seed 0, 60 000 x 3",
        "simulator": model.group(0) if model else first,
        "instruction_set": kr.instruction_set(),
    }
