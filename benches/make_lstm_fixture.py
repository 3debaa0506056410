"""Write the LSTM benchmark model: 2 layers × 64 hidden, D = 3, timestep 100, window and streaming.

    python benches/make_lstm_fixture.py          # from the repository root; rewrites benches/fixtures/

The model is untrained: torch's default initialisation (uniform ±1/√H) under
``torch.manual_seed(0)``, every parameter then rounded to 4 decimals (the speed of a step does
not depend on the values; the rounding keeps the JSON files small and their numbers exact in
float64). The scaler is fitted on the benchmark signal, the simulator's foam/tap velocity, 60 s
at 1 kHz, seed 0, so the inputs span [−0.5, 0.5] as a trained model's would. Both files hold
the same weights (``lstm_2x64_window.json`` and ``lstm_2x64_streaming.json`` differ only in
``mode``) and are written by the one writer (``kinred_rs.training.export`` through
``kinred_rs.weights``). Deterministic: running it
twice gives the same bytes (with the same torch).
"""

import sys
from pathlib import Path

import numpy as np
import torch

import kinred_rs as kr
from kinred_rs.training.export import data_fingerprint, export_lstm
from kinred_rs.training.labels import Scaler
from kinred_rs.training.train_lstm import LstmFlag

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = Path(__file__).resolve().parent / "fixtures"
DOF, HIDDEN, LAYERS, TIMESTEP = 3, 64, 2, 100
SEED = 0
DECIMALS = 4


def benchmark_signal() -> np.ndarray:
    """The benches' signal: foam/tap velocity, 60 s at 1 kHz, seed 0, (60 000, 3)."""
    return np.ascontiguousarray(kr.simulate("foam", "tap", 60.0, seed=0).velocity, dtype=np.float64)


def benchmark_model() -> LstmFlag:
    torch.manual_seed(SEED)
    model = LstmFlag(DOF, HIDDEN, LAYERS).double()
    scale = 10.0**DECIMALS
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.round(p * scale) / scale)
    return model.eval()


def main() -> int:
    x = benchmark_signal()
    scaler = Scaler.fit([x])
    model = benchmark_model()
    info = {
        "epochs": 0,
        "loss": "none",
        "init": f"untrained: torch default init, torch.manual_seed({SEED}), rounded to {DECIMALS} decimals",
        "purpose": "benchmark fixture (benches/make_lstm_fixture.py); its decisions mean nothing",
        "data": data_fingerprint([x]),
    }
    for mode in ("window", "streaming"):
        path = export_lstm(
            model,
            FIXTURES / f"lstm_2x64_{mode}.json",
            mode=mode,
            signal="velocity",
            timestep=TIMESTEP,
            scaler=scaler,
            labels={"alpha": 0.1, "magnitude": "current", "comparison": "strict"},
            trainer_info=info,
        )
        m = kr.LstmModel.load(path)  # the Rust loader accepts it
        assert (m.mode, m.input_size, m.hidden_size, m.num_layers, m.timestep) == (mode, DOF, HIDDEN, LAYERS, TIMESTEP)
        print(f"wrote {path.relative_to(ROOT)} ({path.stat().st_size:,} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
