"""The kinred command: each subcommand runs, outputs what it says, and fails with one line."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import prose_check
import pytest

import kinred_rs as kr
from kinred_rs import teleop as tp
from kinred_rs.lstm import default_model, model_for

from reference import hpw_psnr as hpw_ref
from reference import pd_flags_and_zoh

KINRED = [sys.executable, "-m", "kinred_rs.cli"]
LEVER = str(kr.lever_log_path("foam"))
LEVER_COLS = "time=time_s,force=F_e_Nm,position=pos_slave_rad"


def run(*args, check=True, timeout=300):
    p = subprocess.run([*KINRED, *map(str, args)], capture_output=True, text=True, timeout=timeout)
    if check:
        assert p.returncode == 0, p.stderr
    return p


def test_console_script_is_installed():
    exe = Path(sys.executable).parent / "kinred"
    assert exe.exists()
    p = subprocess.run([str(exe), "--version"], capture_output=True, text=True)
    assert p.returncode == 0 and p.stdout.startswith("kinred ")


def test_simulate_is_byte_identical_for_a_seed(tmp_path):
    a, b, c = tmp_path / "a.txt", tmp_path / "b.txt", tmp_path / "c.txt"
    run("simulate", "--material", "wood", "--motion", "drag", "--seconds", "2", "--seed", "7", "-o", a)
    run("simulate", "--material", "wood", "--motion", "drag", "--seconds", "2", "--seed", "7", "-o", b)
    run("simulate", "--material", "wood", "--motion", "drag", "--seconds", "2", "--seed", "8", "-o", c)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    rec = kr.read_recording(a)
    assert len(rec) == 2000 and rec.force.shape == (2000, 3)


def test_encode_writes_flags_and_reconstruction(tmp_path):
    src = tmp_path / "s.txt"
    run("simulate", "--material", "foam", "--motion", "tap", "--seconds", "3", "--seed", "1", "-o", src)
    out = tmp_path / "o.npz"
    run("encode", src, "--signal", "force", "--codec", "pd", "--k", "0.1", "-o", out)
    z = np.load(out)
    assert z["flags"].dtype == bool and z["flags"].shape == (3000,)
    assert z["reconstruction"].dtype == np.float64 and z["reconstruction"].shape == (3000, 3)
    rec = kr.read_recording(src)
    want_f, want_r = pd_flags_and_zoh(rec.force, 0.1)
    np.testing.assert_array_equal(z["flags"], want_f)
    np.testing.assert_array_equal(z["reconstruction"], want_r)


@pytest.mark.parametrize("codec", ["pd", "pd-folp"])
def test_evaluate_json_on_the_lever_log(codec):
    p = run("evaluate", LEVER, "--columns", LEVER_COLS, "--signal", "force", "--codec", codec, "--k", "0.1", "--json")
    d = json.loads(p.stdout)
    for key in ("n", "transmitted", "rate", "bits", "hpw_psnr_mean"):
        assert key in d
    assert d["n"] == 9816 and d["dof"] == 1
    assert d["bits"] == 8 * d["transmitted"]
    if codec == "pd":
        assert round(d["rate"], 3) == 0.150


def test_evaluate_position_with_velocity_recovery():
    p = run("evaluate", LEVER, "--columns", LEVER_COLS, "--signal", "position", "--recovery", "velocity", "--json")
    d = json.loads(p.stdout)
    assert d["codec"] == "pd+velocity-recovery" and d["bits"] == 16 * d["transmitted"]


#: Every section of the report (its "## " headings, in order) and every figure it must have.
SECTIONS = ["Our numbers beside the thesis's claims (k = 0.1)", "The LSTM transmit-flag codec against PD (α = 0.1)",
            "Tapping against dragging (§3.6), PD + ZOH at k = 0.1", "Every dataset at k = 0.1",
            "Real lever logs: PD at k = 0.1 on F_e_Nm", "The GBDT force predictor against ZOH and FOLP (§2.6, §5.5)",
            "Clustering codecs (§2.5, §5.3–5.4), foam tapping", "Dimensionality-reduction codecs (§2.4, chapter 4)",
            "The closed loop: codecs under delay and loss (issue 7)",
            "Time-domain passivity in the closed loop (issue 15)", "The shipped models outside their training data",
            "Position: own deadband against velocity-assisted recovery (eq. 2.7), k = 0.1", "Figures"]
FIGURES = (["loop_marble_tap", "loop_foam_drag", "passivity_marble_tap", "passivity_delay", "sweep_lever_force",
            "transmitted_lever_foam_force",
            "predictive_marble_tap", "predicted_zoh", "predicted_folp", "predicted_gbdt", "predicted_hpw",
            "drt_bits_foam_tap", "cluster_k_kmeans", "cluster_k_hierarchical"]
           + [f"transmitted_{d}_{s}" for d in ("foam_tap", "foam_drag") for s in ("velocity", "force")]
           + [f"{p}_{s}" for p in ("sweep_foam_tap", "sweep_all", "lstm_sweep_foam_tap", "cluster_compare_foam_tap")
              for s in ("velocity", "force")]
           + [f"lstm_foam_tap_{s}_{m}" for s in ("velocity", "force") for m in ("window", "streaming")]
           + [f"drt_{p}_marble_tap_{s}" for p in ("embeddings", "hpw") for s in ("force", "position_velocity")])


_strict = prose_check.strict_json


def test_reproduce_writes_a_report(tmp_path):
    # seed 1: a second seed beside the demo's 0, so that a sentence with fixed numbers shows up
    p = run("reproduce", "--out", tmp_path / "r", "--seconds", "3", "--seed", "1", "--quiet", timeout=1200)
    report = tmp_path / "r" / "report.md"
    assert str(report) in p.stdout
    text = report.read_text()
    assert "beside the thesis's claims" in text and "lever_foam" in text
    # every section, in order, with content; nothing skipped or left out
    heads = [line[3:] for line in text.splitlines() if line.startswith("## ")]
    assert heads == SECTIONS
    for part in text.split("\n## ")[1:]:
        body = part.split("\n", 1)[1]
        assert len(body.strip()) > 200, part[:80]
    assert "**Skipped**" not in text and "Not computed" not in text
    # every number of every sentence was read from results.json (tests/prose_check.py)
    assert prose_check.check(tmp_path / "r") == []
    assert len(_strict((tmp_path / "r" / "prose.json").read_text())) > 100
    figs = {f.stem: f for f in (tmp_path / "r" / "figures").glob("*.png")}
    assert sorted(figs) == sorted(FIGURES) and len(FIGURES) == 34
    for name, f in figs.items():
        assert f.stat().st_size > 5000 and f"](figures/{name}.png)" in text
    res = _strict((tmp_path / "r" / "results.json").read_text())
    assert res["skipped"] == [] and len(res["generalisation"]) > 20 and res["generalisation_demo"]["n_test"] > 0
    # windowed HPW-PSNR beside the claims: the median window of N = 500, recomputed for one row
    row = next(r for r in res["rows"] if r["dataset"] == "foam_tap" and r["signal"] == "force"
               and r["codec"] == "pd" and abs(r["k"] - 0.1) < 1e-9)
    x = kr.read_recording(tmp_path / "r" / "data" / "foam_tap.txt").force
    _, recon = kr.deadband_codec(x, 0.1)
    means = [float(np.mean(hpw_ref(x[s:s + 500], recon[s:s + 500]))) for s in range(0, len(x), 500)]
    assert row["hpw_windows"]["windows"] == len(means)
    median = row["hpw_windows"]["median"]
    assert (median == "inf" and np.median(means) == np.inf) or median == pytest.approx(np.median(means), rel=1e-9)
    # the predictive scheme with real updates: fixed, retrained as the thesis (full), continued
    labels = {(r["span"], r["label"]) for r in res["predictive_retrain"]}
    assert {("excerpt", "gbdt"), ("excerpt", "gbdt-full"), ("excerpt", "gbdt-continue"), ("excerpt", "zoh"),
            ("whole", "gbdt-continue")} <= labels
    full = next(r for r in res["predictive_retrain"] if r["label"] == "gbdt-full")
    assert full["refreshes"] == full["updates"] // full["refresh_every"] and full["n"] == 1000
    assert len(res["rows"]) == 8 * 2 * 2 * 19 + 4 * 2 * 19
    assert len(list((tmp_path / "r" / "data").glob("*.txt"))) == 8
    # the LSTM against PD: 8 datasets × 2 signals × 2 modes at α = 0.1, and the α sweep on foam tapping
    assert len(res["lstm"]) == 8 * 2 * 2
    sweep = res["lstm_sweep"]
    assert sorted({r["alpha"] for r in sweep}) == [0.02, 0.05, 0.1, 0.15, 0.2] and len(sweep) == 2 * 2 * 5
    assert "The α sweep on foam tapping" in text and "Tapping against dragging (§3.6), LSTM" in text
    for sig in ("velocity", "force"):
        assert (tmp_path / "r" / "figures" / f"lstm_sweep_foam_tap_{sig}.png").stat().st_size > 5000
    # one row recomputed from the data file the report wrote, with numpy for the comparisons
    row = next(r for r in res["lstm"] if r["dataset"] == "wood_drag" and r["signal"] == "force"
               and r["mode"] == "streaming")
    x = kr.read_recording(tmp_path / "r" / "data" / "wood_drag.txt").force
    flags, _ = kr.LstmEncoder(default_model("force", "streaming")).encode(x)
    pd_cur, _ = kr.deadband_codec(x, 0.1, magnitude="current")
    assert row["n"] == len(x) and row["rate"] == pytest.approx(np.mean(flags), abs=1e-12)
    assert row["disagree_pd_current"] == pytest.approx(np.mean(flags != pd_cur), abs=1e-12)
    # the force predictive scheme: 2 recordings × 10 α_f × 3 predictors, one row recomputed
    assert len(res["predictive"]) == 2 * 10 * 3 and "The GBDT force predictor" in text
    assert (tmp_path / "r" / "figures" / "predictive_marble_tap.png").stat().st_size > 5000
    row = next(r for r in res["predictive"] if r["dataset"] == "foam_tap" and r["predictor"] == "zoh"
               and r["alpha_f"] == 0.1)
    rec = kr.read_recording(tmp_path / "r" / "data" / "foam_tap.txt")
    f = rec.force
    held, updates = None, 0
    for x in f:  # ZOH under eq. 2.66, independently
        if held is None or np.linalg.norm(x - held) > 0.1 * np.linalg.norm(x):
            held, updates = x, updates + 1
    assert row["updates"] == updates
    # the closed loop: 2 datasets × 8 codecs × (5 delays + 3 losses), the k = 0 check, the UDP run,
    # and one row recomputed from the data file the report wrote
    assert len(res["loop"]) == 2 * 8 * 8 and res["loop_exact"] is True and "The closed loop" in text
    assert res["udp"]["op"]["sent"] == (res["udp"]["top"]["received"]["accepted"]
                                        + res["udp"]["top"]["received"]["stale"] + res["udp"]["op"]["channel"]["lost"])
    row = next(r for r in res["loop"] if r["dataset"] == "marble_tap" and r["codec"] == "pd-zoh k=0.1"
               and r["delay_ms"] == 25.0)
    rec = kr.read_recording(tmp_path / "r" / "data" / "marble_tap.txt")
    again = tp.run_loop(rec, "marble", position_codec=tp.codec("pd"), force_codec=tp.codec("pd"),
                        forward=tp.Channel(delay_ms=25.0, seed=0), backward=tp.Channel(delay_ms=25.0, seed=1))
    assert again["metrics"]["force_rate"] == row["force_rate"] and again["metrics"]["hpw_psnr"] == row["hpw_psnr"]
    assert (tmp_path / "r" / "figures" / "loop_foam_drag.png").stat().st_size > 5000


#: Runs the command with one package unimportable, as on a machine without that extra.
WITHOUT = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name == {0!r} or name.startswith({0!r} + "."):
            raise ImportError("No module named " + repr(name))
sys.meta_path.insert(0, Block())
from kinred_rs.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("package, section", [("sklearn", "cluster"), ("umap", "drt"), ("lightgbm", "predictive")])
def test_reproduce_fails_loudly_without_an_extra(tmp_path, package, section):
    p = subprocess.run([sys.executable, "-c", WITHOUT.format(package), "reproduce", "--out", str(tmp_path / "r"),
                        "--seconds", "2", "--quiet"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert f"the {section} section cannot be computed" in p.stderr and f"--skip {section}" in p.stderr
    assert not (tmp_path / "r").exists()  # refused before any work


def test_reproduce_skip_sections(tmp_path):
    skip = "lstm,predictive,cluster,drt,loop,udp,passivity,generalisation"
    run("reproduce", "--out", tmp_path / "r", "--seconds", "2", "--quiet", "--skip", skip, timeout=600)
    text = (tmp_path / "r" / "report.md").read_text()
    for s in skip.split(","):
        assert f"**Skipped** (`--skip {s}`)" in text or s == "udp"
    res = _strict((tmp_path / "r" / "results.json").read_text())
    assert res["skipped"] == sorted(skip.split(",")) and res["lstm"] == [] and res["loop"] == []
    assert "Our numbers beside the thesis's claims" in text
    p = run("reproduce", "--out", tmp_path / "q", "--skip", "nosuch", check=False)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "unknown section 'nosuch'" in p.stderr


@pytest.mark.parametrize(
    "content, needle",
    [
        (b"", "file is empty"),
        (b"time SF_x MV_x MP_x\n", "header only"),
        (b"0 1 2 3\n1 nan 2 3\n", ":2:"),
        (b"0 1 2 3\n1 2 3\n", ":2:"),
        (b"0 1 2 3\n1 x 2 3\n", ":2:"),
        (b"0 1 2 3\n0 1 2 3\n", ":2:"),
        (b"\x00\x01\xff\xfe garbage", "binary"),
    ],
)
def test_bad_recording_gives_one_line_and_exit_2(tmp_path, content, needle):
    f = tmp_path / "bad.txt"
    f.write_bytes(content)
    p = run("evaluate", f, "--json", check=False)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("kinred: error: ") and needle in lines[0] and "bad.txt" in lines[0]
    assert "Traceback" not in p.stderr and p.stdout == ""


def test_missing_file_and_bad_option_exit_nonzero(tmp_path):
    p = run("evaluate", tmp_path / "nope.txt", check=False)
    assert p.returncode == 2 and "nope.txt" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    p = run("evaluate", LEVER, "--columns", "force=NoSuchColumn", check=False)
    assert p.returncode == 2 and "NoSuchColumn" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    p = run("evaluate", LEVER, "--columns", LEVER_COLS, "--k", "-1", check=False)
    assert p.returncode == 2 and "invalid k" in p.stderr
    p = run("simulate", "--material", "steel", "--motion", "tap", "-o", tmp_path / "x", check=False)
    assert p.returncode == 2  # argparse's own usage error


def test_cli_main_in_process(tmp_path, capsys):
    from kinred_rs.cli import main

    assert main(["evaluate", LEVER, "--columns", LEVER_COLS, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n"] == 9816
    assert main(["evaluate", str(tmp_path / "missing.txt")]) == 2
    assert "missing.txt" in capsys.readouterr().err


def test_environment_has_no_torch_dependency():
    # the runtime of kinred_rs needs numpy only
    import importlib.metadata as md

    reqs = md.requires("kinred-rs") or []
    runtime = [r for r in reqs if "extra ==" not in r]
    assert [r.split(">")[0].split("=")[0].strip() for r in runtime] == ["numpy"]


FIXTURES = Path(__file__).parent / "fixtures"


@pytest.mark.parametrize("codec", ["lstm", "lstm-folp"])
def test_lstm_codec_through_the_cli(tmp_path, codec):
    src = tmp_path / "s.txt"
    run("simulate", "--material", "foam", "--motion", "tap", "--seconds", "2", "--seed", "1", "-o", src)
    model = FIXTURES / "lstm_window.json"
    p = run("evaluate", src, "--signal", "velocity", "--codec", codec, "--model", model, "--json")
    d = json.loads(p.stdout)
    assert d["codec"] == codec and d["n"] == 2000 and d["k"] == kr.LstmModel.load(model).alpha
    out = tmp_path / "o.npz"
    run("encode", src, "--signal", "velocity", "--codec", codec, "--model", model, "-o", out)
    z = np.load(out)
    flags, _ = kr.LstmEncoder(kr.LstmModel.load(model)).encode(kr.read_recording(src).velocity)
    np.testing.assert_array_equal(z["flags"], flags)
    assert z["reconstruction"].shape == (2000, 3)


def test_shipped_lstm_models_through_the_cli(tmp_path):
    src = tmp_path / "s.txt"
    run("simulate", "--material", "wood", "--motion", "drag", "--seconds", "2", "--seed", "5", "-o", src)
    x = kr.read_recording(src).force
    for mode, k in (("window", "0.1"), ("streaming", "0.05")):
        p = run("evaluate", src, "--codec", "lstm", "--lstm-mode", mode, "--k", k, "--json")
        d = json.loads(p.stdout)
        flags, _ = kr.LstmEncoder(model_for("force", mode, float(k))).encode(x)
        assert d["k"] == float(k) and d["rate"] == pytest.approx(np.mean(flags), abs=1e-12)
    bad = subprocess.run([*KINRED, "evaluate", str(src), "--codec", "lstm", "--k", "0.07"], capture_output=True,
                         text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "shipped: 0.02, 0.05, 0.1" in bad.stderr


def test_bad_weights_file_through_the_cli(tmp_path):
    src = tmp_path / "s.txt"
    run("simulate", "--material", "foam", "--motion", "tap", "--seconds", "1", "-o", src)
    bad = tmp_path / "bad.json"
    bad.write_text('{"kind": "kinred.lstm", "format_version": 7}')
    p = run("evaluate", src, "--signal", "velocity", "--codec", "lstm", "--model", bad, check=False)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "bad.json" in p.stderr and "format_version" in p.stderr


def test_train_lstm_through_the_cli(tmp_path):
    src = tmp_path / "s.txt"
    run("simulate", "--material", "foam", "--motion", "tap", "--seconds", "2", "--seed", "3", "-o", src)
    out = tmp_path / "m.json"
    root = Path(__file__).resolve().parents[1]
    p = subprocess.run([*KINRED, "train", "lstm", "--signal", "velocity", "--alpha", "0.1", "-o", str(out),
                        "--epochs", "1", "--hidden", "4", "--layers", "1", "--timestep", "10", "--quiet", str(src)],
                       capture_output=True, text=True, timeout=300, cwd=root)
    assert p.returncode == 0, p.stderr
    model = kr.LstmModel.load(out)
    assert (model.hidden_size, model.num_layers, model.timestep, model.alpha) == (4, 1, 10, 0.1)
    d = json.loads(run("evaluate", src, "--signal", "velocity", "--codec", "lstm", "--model", out, "--json").stdout)
    assert d["n"] == 2000
