"""`kinred_rs.instruction_set()` names what the CPU has, read independently from /proc/cpuinfo."""

import platform
from pathlib import Path

import kinred_rs as kr


def cpu_flags() -> set[str]:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            return set(value.split())
    return set()


def test_instruction_set_is_one_of_the_three():
    assert kr.instruction_set() in ("baseline", "avx2+fma", "avx512")


def test_instruction_set_follows_the_cpu_flags():
    # Linux (CI and the supported platform); other architectures have no x86 flags: baseline
    flags = cpu_flags() if platform.machine() == "x86_64" else set()
    avx2 = {"avx2", "fma"} <= flags
    if avx2 and {"avx512f", "avx512bw"} <= flags:
        expected = "avx512"
    elif avx2:
        expected = "avx2+fma"
    else:
        expected = "baseline"
    assert kr.instruction_set() == expected
