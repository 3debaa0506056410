"""pytest-benchmark of the LSTM transmit-flag codec's per-tick decision through the binding,
beside torch and onnxruntime running the same weights, in the same run.

Run with ``make bench`` (or ``pytest -q benches/test_bench_lstm.py --benchmark-only``);
pyproject's addopts skip benchmarks otherwise. ``extra_info`` as in ``test_bench_python.py``
(``impl``, ``short``, ``elements``, ``reference``), plus ``max_abs_diff``: the largest
|output − kinred_rs's output| over the correctness stretch.

The model is the benchmark fixture ``benches/fixtures/lstm_2x64_{streaming,window}.json``
(2 layers × 64 hidden, D = 3, timestep 100, the same untrained weights in both files;
``benches/make_lstm_fixture.py``). Every peer is built from that JSON: torch ``nn.LSTM`` +
``nn.Linear`` with its parameters copied in, two ``nn.LSTMCell`` with the ``nn.LSTM``'s
weights, and onnxruntime sessions of graphs exported from the float32 ``nn.LSTM`` with
``torch.onnx.export``. Everything runs on one thread (``torch.set_num_threads(1)``,
onnxruntime ``intra_op_num_threads = inter_op_num_threads = 1``); torch runs under
``torch.inference_mode()``, entered once around the timing as a control loop would.

Two decisions, each timed per call, one tick per call, walking through the signal of the
criterion benches (``benches/lstm.rs``): the simulator's foam/tap velocity, 60 s at 1 kHz,
seed 0.

- ``lstm_streaming/2x64``: ``LstmEncoder(model).push(sample)`` of a streaming model (raw
  3-float tuple in; normalisation, one LSTM step with (h, c) carried, head, decision); torch
  ``nn.LSTM`` fed one (1, 1, 3) step with the carried (h, c) (float32 also with oneDNN off:
  its per-call set-up dominates one step); the two ``LSTMCell`` + the head; onnxruntime running
  a one-step graph with h, c as inputs and outputs, fed back each tick.
- ``lstm_window/2x64_t100``: a window encoder's ``push`` at steady state (window full); torch
  ``nn.LSTM`` over the (1, 100, 3) window from a zero state; onnxruntime over the window.

The peers get each tick's input already normalised and already a tensor / array of their
dtype (built before the timing); kinred_rs gets the raw sample and normalises it inside the
timed call. Each peer returns the model's output as a Python float (the decision is output >
0; the first sample is always sent, as the binding's rule). Speed is reported, never
asserted; after the timing every peer's outputs are asserted equal to kinred_rs's: to 1e-5
for float64 torch (kinred computes in float32 with the cell state in float64: docs/lstm.md),
1e-4 for float32 torch and onnxruntime.
"""

import itertools
import json
import warnings
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import onnxruntime as ort
import pytest
import torch
from lstm_common import torch_net
from torch import nn

import kinred_rs as kr

FIXTURES = Path(__file__).resolve().parent / "fixtures"
N = 60_000
DOF = 3
TIMESTEP = 100
#: Ticks of the streaming correctness stretch (from a zero state, as the encoder starts).
STREAM_CHECK = 2_000
#: Full windows of the window correctness stretch and of the peers' timed walk.
WINDOW_CHECK = 200
WINDOW_WALK = 2_000
#: Tolerances against kinred_rs's outputs.
TOL_FLOAT64 = 1e-5
TOL_FLOAT32 = 1e-4
#: Calls per round and rounds: a step is 5–60 µs, a window decision 0.2–1 ms; the median is
#: over rounds, per call.
STEP_ITERATIONS, STEP_ROUNDS = 200, 500
WINDOW_ITERATIONS, WINDOW_ROUNDS = 5, 300

DTYPES = {"float32": torch.float32, "float64": torch.float64}
STREAMING = "lstm_streaming/2x64"
WINDOW = "lstm_window/2x64_t100"


def info(benchmark, impl: str, short: str, reference: bool = False) -> None:
    benchmark.extra_info.update(impl=impl, short=short, elements=1, reference=reference)


def walk(benchmark, call: Callable, inputs: Sequence, iterations: int, rounds: int, warmup: int) -> None:
    """Time ``call(x)`` once per tick, x the next of ``inputs`` (cycled)."""
    nxt = itertools.cycle(inputs).__next__

    def tick():
        return call(nxt())

    benchmark.pedantic(tick, iterations=iterations, rounds=rounds, warmup_rounds=warmup)


def check(benchmark, got: np.ndarray, want: np.ndarray, tol: float) -> None:
    diff = float(np.max(np.abs(np.asarray(got, dtype=np.float64) - want)))
    benchmark.extra_info["max_abs_diff"] = diff
    assert diff <= tol, f"max |output − kinred_rs| = {diff:.3g} > {tol:g}"


# --- fixtures -----------------------------------------------------------------------------


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="module")
def velocity() -> np.ndarray:
    """(60 000, 3) float64 velocity of the simulated foam/tap recording, seed 0."""
    v = np.ascontiguousarray(kr.simulate("foam", "tap", 60.0, seed=0).velocity, dtype=np.float64)
    assert v.shape == (N, DOF)
    return v


@pytest.fixture(scope="module")
def doc() -> dict:
    """The weights document (both fixture files hold the same weights; only ``mode`` differs)."""
    w = json.loads((FIXTURES / "lstm_2x64_window.json").read_text())
    s = json.loads((FIXTURES / "lstm_2x64_streaming.json").read_text())
    assert (w.pop("mode"), s.pop("mode")) == ("window", "streaming") and w == s
    assert (w["input_size"], w["hidden_size"], w["num_layers"], w["timestep"]) == (DOF, 64, 2, TIMESTEP)
    return w


def model(mode: str) -> kr.LstmModel:
    m = kr.LstmModel.load(FIXTURES / f"lstm_2x64_{mode}.json")
    assert m.mode == mode
    return m


@pytest.fixture(scope="module")
def normalised(velocity, doc) -> np.ndarray:
    """x' = (x − min) / (max − min) − 0.5 with the model's scaler, float64 (N, 3)."""
    lo, hi = np.asarray(doc["scaler"]["min"]), np.asarray(doc["scaler"]["max"])
    return (velocity - lo) / (hi - lo) - 0.5


@pytest.fixture(scope="module")
def rows(velocity) -> list[tuple[float, ...]]:
    """The raw samples as the 3-float tuples a control loop hands to ``push``."""
    return [tuple(map(float, r)) for r in velocity]


@pytest.fixture(scope="module")
def kinred_streaming(velocity) -> np.ndarray:
    """kinred_rs's outputs over the first STREAM_CHECK ticks, streaming from a zero state."""
    return kr.LstmEncoder(model("streaming")).encode(velocity[:STREAM_CHECK])[1]


@pytest.fixture(scope="module")
def kinred_window(velocity) -> np.ndarray:
    """kinred_rs's outputs at the WINDOW_CHECK first full windows (ticks 99 … 99 + WINDOW_CHECK − 1)."""
    out = kr.LstmEncoder(model("window")).encode(velocity[: TIMESTEP - 1 + WINDOW_CHECK])[1]
    return out[TIMESTEP - 1 :]


def torch_cells(lstm: nn.LSTM) -> list[nn.LSTMCell]:
    """One ``nn.LSTMCell`` per layer with the ``nn.LSTM``'s weights."""
    cells = []
    dtype = lstm.weight_hh_l0.dtype
    with torch.no_grad():
        for i in range(lstm.num_layers):
            cell = nn.LSTMCell(lstm.input_size if i == 0 else lstm.hidden_size, lstm.hidden_size).to(dtype)
            for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
                getattr(cell, name).copy_(getattr(lstm, f"{name}_l{i}"))
            cells.append(cell.eval())
    return cells


def windows(xn: np.ndarray, count: int) -> np.ndarray:
    """The ``count`` first full windows of ``xn``: (count, TIMESTEP, D), window i ending at tick 99 + i."""
    return np.lib.stride_tricks.sliding_window_view(xn, (TIMESTEP, DOF))[:count, 0]


# --- onnxruntime ----------------------------------------------------------------------------


class OneStep(nn.Module):
    """One LSTM step with the state as inputs and outputs: (x (1, 1, D), h, c) → (y, h', c')."""

    def __init__(self, lstm: nn.LSTM, head: nn.Linear) -> None:
        super().__init__()
        self.lstm, self.head = lstm, head

    def forward(self, x, h, c):
        out, (h2, c2) = self.lstm(x, (h, c))
        return self.head(out[:, -1]), h2, c2


class Window(nn.Module):
    """The window decision: (x (1, T, D)) → y, from a zero state."""

    def __init__(self, lstm: nn.LSTM, head: nn.Linear) -> None:
        super().__init__()
        self.lstm, self.head = lstm, head

    def forward(self, x):
        out, _ = self.lstm(x)
        return self.head(out[:, -1])


def session(path: Path) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


@pytest.fixture(scope="module")
def onnx_sessions(doc, tmp_path_factory) -> dict[str, ort.InferenceSession]:
    """float32 graphs exported by ``torch.onnx.export`` (its default, the dynamo exporter,
    which needs onnxscript) from the float32 ``nn.LSTM``: ``step`` and ``window``."""
    lstm, head = torch_net(doc, torch.float32)
    lay, hid = doc["num_layers"], doc["hidden_size"]
    d = tmp_path_factory.mktemp("onnx")
    state = torch.zeros(lay, 1, hid)
    graphs = {
        "step": (OneStep(lstm, head), (torch.zeros(1, 1, DOF), state, state.clone()), ["x", "h", "c"],
                 ["y", "h_out", "c_out"]),
        "window": (Window(lstm, head), (torch.zeros(1, TIMESTEP, DOF),), ["x"], ["y"]),
    }
    out = {}
    for name, (module, args, inputs, outputs) in graphs.items():
        path = d / f"lstm_2x64_{name}.onnx"
        with warnings.catch_warnings():
            # the exporter notes that nn.LSTM re-assigns its flat weights while traced: harmless
            warnings.filterwarnings("ignore", message="The tensor attributes .*_flat_weights", category=UserWarning)
            torch.onnx.export(module.eval(), args, str(path), input_names=inputs, output_names=outputs,
                              external_data=False, verbose=False)
        out[name] = session(path)
    return out


# --- streaming: one step per tick ---------------------------------------------------------


class TorchLstmStep:
    """``nn.LSTM`` fed one step, (h, c) carried from tick to tick."""

    def __init__(self, lstm: nn.LSTM, head: nn.Linear) -> None:
        self.lstm, self.head = lstm, head
        dtype = lstm.weight_hh_l0.dtype
        z = torch.zeros(lstm.num_layers, 1, lstm.hidden_size, dtype=dtype)
        self.state = (z, z.clone())

    def step(self, x: torch.Tensor) -> float:
        out, self.state = self.lstm(x, self.state)
        return self.head(out).item()


class TorchCellsStep:
    """Two ``nn.LSTMCell`` (layer 0, layer 1) + the head, each cell's (h, c) carried."""

    def __init__(self, cells: list[nn.LSTMCell], head: nn.Linear) -> None:
        assert len(cells) == 2
        self.cell0, self.cell1 = cells
        self.head = head
        dtype = head.weight.dtype
        z = torch.zeros(1, head.in_features, dtype=dtype)
        self.s0, self.s1 = (z, z.clone()), (z.clone(), z.clone())

    def step(self, x: torch.Tensor) -> float:
        self.s0 = self.cell0(x, self.s0)
        self.s1 = self.cell1(self.s0[0], self.s1)
        return self.head(self.s1[0]).item()


class OrtStep:
    """The one-step graph, its h and c outputs fed back as the next tick's inputs."""

    def __init__(self, sess: ort.InferenceSession, layers: int, hidden: int) -> None:
        self.run = sess.run
        self.h = np.zeros((layers, 1, hidden), np.float32)
        self.c = np.zeros((layers, 1, hidden), np.float32)

    def step(self, x: np.ndarray) -> float:
        y, self.h, self.c = self.run(None, {"x": x, "h": self.h, "c": self.c})
        return float(y[0, 0])


def torch_inputs(xn: np.ndarray, dtype: torch.dtype, shape: tuple[int, ...]) -> list[torch.Tensor]:
    """One tensor per tick, already of the peer's dtype and shape."""
    t = torch.as_tensor(np.ascontiguousarray(xn)).to(dtype)
    return [r.reshape(shape).contiguous() for r in t]


def test_streaming_kinred(benchmark, rows, velocity, normalised, doc, kinred_streaming):
    benchmark.group = STREAMING
    info(benchmark, "kinred_rs LstmEncoder.push(tuple), streaming", "kinred_rs", reference=True)
    enc = kr.LstmEncoder(model("streaming"))
    walk(benchmark, enc.push, rows, STEP_ITERATIONS, STEP_ROUNDS, warmup=5)
    # the binding against torch in float64, the whole stretch in one nn.LSTM call
    lstm, head = torch_net(doc, torch.float64)
    with torch.inference_mode():
        out, _ = lstm(torch.as_tensor(normalised[:STREAM_CHECK]).unsqueeze(0))
        want = head(out[0]).squeeze(-1).numpy()
    check(benchmark, kinred_streaming, want, TOL_FLOAT64)
    # push and encode make the same decisions
    enc = kr.LstmEncoder(model("streaming"))
    flags = [enc.push(r) for r in rows[:STREAM_CHECK]]
    assert flags == list(kr.LstmEncoder(model("streaming")).encode(velocity[:STREAM_CHECK])[0])


@pytest.mark.parametrize("dtype, onednn", [("float32", True), ("float32", False), ("float64", True)],
                         ids=["float32", "float32-onednn-off", "float64"])
@pytest.mark.filterwarnings("ignore:TF32 acceleration on top of oneDNN:UserWarning")
def test_streaming_torch_lstm(benchmark, doc, normalised, kinred_streaming, dtype, onednn):
    """torch's CPU nn.LSTM runs float32 through oneDNN by default (``torch.backends.mkldnn``),
    whose per-call set-up dominates a single step; the ``onednn-off`` variant turns it off."""
    benchmark.group = STREAMING
    label = f"{dtype}{'' if onednn else ', oneDNN off'}"
    info(benchmark, f"torch nn.LSTM, one step, (h, c) carried ({label})", f"nn.LSTM {label}")
    lstm, head = torch_net(doc, DTYPES[dtype])
    xs = torch_inputs(normalised, DTYPES[dtype], (1, 1, DOF))
    with torch.inference_mode(), torch.backends.mkldnn.flags(enabled=onednn):
        walk(benchmark, TorchLstmStep(lstm, head).step, xs, STEP_ITERATIONS, STEP_ROUNDS, warmup=5)
        fresh = TorchLstmStep(lstm, head)
        got = [fresh.step(x) for x in xs[:STREAM_CHECK]]
    check(benchmark, got, kinred_streaming, TOL_FLOAT64 if dtype == "float64" else TOL_FLOAT32)


@pytest.mark.parametrize("dtype", DTYPES)
def test_streaming_torch_cells(benchmark, doc, normalised, kinred_streaming, dtype):
    benchmark.group = STREAMING
    info(benchmark, f"torch 2 × nn.LSTMCell + head, (h, c) carried ({dtype})", f"LSTMCell {dtype}")
    lstm, head = torch_net(doc, DTYPES[dtype])
    cells = torch_cells(lstm)
    xs = torch_inputs(normalised, DTYPES[dtype], (1, DOF))
    with torch.inference_mode():
        walk(benchmark, TorchCellsStep(cells, head).step, xs, STEP_ITERATIONS, STEP_ROUNDS, warmup=5)
        fresh = TorchCellsStep(cells, head)
        got = [fresh.step(x) for x in xs[:STREAM_CHECK]]
    check(benchmark, got, kinred_streaming, TOL_FLOAT64 if dtype == "float64" else TOL_FLOAT32)


def test_streaming_onnxruntime(benchmark, doc, normalised, onnx_sessions, kinred_streaming):
    benchmark.group = STREAMING
    info(benchmark, "onnxruntime, one-step graph, (h, c) fed back (float32)", "onnxruntime")
    xs = [np.ascontiguousarray(r, dtype=np.float32).reshape(1, 1, DOF) for r in normalised]
    lay, hid = doc["num_layers"], doc["hidden_size"]
    walk(benchmark, OrtStep(onnx_sessions["step"], lay, hid).step, xs, STEP_ITERATIONS, STEP_ROUNDS, warmup=5)
    fresh = OrtStep(onnx_sessions["step"], lay, hid)
    got = [fresh.step(x) for x in xs[:STREAM_CHECK]]
    check(benchmark, got, kinred_streaming, TOL_FLOAT32)


# --- window: re-run the last 100 samples per tick -----------------------------------------


def test_window_kinred(benchmark, rows, velocity, normalised, doc, kinred_window):
    benchmark.group = WINDOW
    info(benchmark, "kinred_rs LstmEncoder.push(tuple), window 100, steady state", "kinred_rs", reference=True)
    enc = kr.LstmEncoder(model("window"))
    for r in rows[:TIMESTEP]:
        enc.push(r)  # the window is full before the first timed call
    walk(benchmark, enc.push, rows[TIMESTEP:], WINDOW_ITERATIONS, WINDOW_ROUNDS, warmup=3)
    # the binding against torch in float64, all the check windows in one batched call
    lstm, head = torch_net(doc, torch.float64)
    with torch.inference_mode():
        out, _ = lstm(torch.as_tensor(windows(normalised, WINDOW_CHECK).copy()))
        want = head(out[:, -1]).squeeze(-1).numpy()
    check(benchmark, kinred_window, want, TOL_FLOAT64)


@pytest.mark.parametrize("dtype", DTYPES)
def test_window_torch_lstm(benchmark, doc, normalised, kinred_window, dtype):
    benchmark.group = WINDOW
    info(benchmark, f"torch nn.LSTM over the (1, 100, 3) window ({dtype})", f"nn.LSTM {dtype}")
    lstm, head = torch_net(doc, DTYPES[dtype])
    all_windows = torch.as_tensor(windows(normalised, WINDOW_WALK).copy()).to(DTYPES[dtype])
    wins = [w.unsqueeze(0).contiguous() for w in all_windows]

    def decide(w: torch.Tensor) -> float:
        out, _ = lstm(w)
        return head(out[:, -1]).item()

    with torch.inference_mode():
        walk(benchmark, decide, wins, WINDOW_ITERATIONS, WINDOW_ROUNDS, warmup=3)
        got = [decide(w) for w in wins[:WINDOW_CHECK]]
    check(benchmark, got, kinred_window, TOL_FLOAT64 if dtype == "float64" else TOL_FLOAT32)


def test_window_onnxruntime(benchmark, normalised, onnx_sessions, kinred_window):
    benchmark.group = WINDOW
    info(benchmark, "onnxruntime over the (1, 100, 3) window (float32)", "onnxruntime")
    run = onnx_sessions["window"].run
    wins = [np.ascontiguousarray(w, dtype=np.float32)[None] for w in windows(normalised, WINDOW_WALK)]

    def decide(w: np.ndarray) -> float:
        return float(run(None, {"x": w})[0][0, 0])

    walk(benchmark, decide, wins, WINDOW_ITERATIONS, WINDOW_ROUNDS, warmup=3)
    got = [decide(w) for w in wins[:WINDOW_CHECK]]
    check(benchmark, got, kinred_window, TOL_FLOAT32)
