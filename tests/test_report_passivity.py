"""The passivity section of ``kinred reproduce`` (issue 15): the study's rows on a short track and
a subset of delays, what TDPA must show in them, the section's prose reading its numbers from the
rows (checked by tests/prose_check.py, independently of the report's code), and its registration."""

import dataclasses
import json
import math

import prose_check
import pytest

from kinred_rs import jsonio
from kinred_rs import teleop as tp
from kinred_rs.prose import Facts
from kinred_rs.report import _FIGURE_ORDER, _SECTION_ORDER, SECTIONS, STUDIES
from kinred_rs.report.common import Context
from kinred_rs.report.passivity import (
    RAW,
    TDPA_DEFAULTS,
    Passivity,
    PassivityRow,
    markdown,
    passivity_codecs,
    passivity_study,
    study_tracks,
)

SECONDS, SEED = 3.0, 1
DELAYS, LOSSES = (0.0, 10.0, 100.0), (0.0, 0.05)


@pytest.fixture(scope="module")
def tracks():
    return study_tracks(SECONDS, SEED)


@pytest.fixture(scope="module")
def study(tracks):
    return passivity_study(tracks, seed=SEED, delays=DELAYS, losses=LOSSES)


def _render(pr, out):
    """The section as reproduce writes it: results, Facts, markdown, and the files prose_check reads."""
    results = {"seconds": SECONDS}
    results.update(Passivity().results(pr))
    ctx = Context(out, SECONDS, SEED, True, (), [], [])
    ctx.facts = Facts(results)
    md = markdown(pr, ctx)
    (out / "results.json").write_text(jsonio.dumps(results, indent=1))
    (out / "prose.json").write_text(jsonio.dumps(ctx.facts.record()))
    (out / "report.md").write_text(md)
    return md, results


def _row(pr, dataset, codec, passivity, delay, loss=0.0):
    return next(r for r in pr.rows if (r.dataset, r.codec, r.passivity, r.delay_ms, r.loss)
                == (dataset, codec, passivity, delay, loss))


def test_rows_are_complete_and_finite(study, tracks):
    codecs = [c for c, _, _ in passivity_codecs()]
    keys = {(r.dataset, r.codec, r.passivity, r.delay_ms, r.loss) for r in study.rows}
    want = {(d, c, p, dl, ls) for d in ("marble_tap", "foam_drag") for c in codecs for p in ("none", "tdpa")
            for dl in DELAYS for ls in LOSSES}
    assert keys == want and len(study.rows) == len(want) == 2 * 4 * 2 * 3 * 2
    assert [r.codec for r in study.drift] == codecs and {r.drift_gain for r in study.drift} == {0.0}
    assert all(r.dataset == "marble_tap" and r.delay_ms == 100.0 and r.loss == 0.0 for r in study.drift)
    assert study.config["runs"] == len(study.rows) + len(study.drift)
    for r in study.rows + study.drift:
        assert r.finite, r
        for f in ("channel_energy_j", "peak_generated_j", "oscillation_n", "hpw_psnr", "hpw_psnr_aligned",
                  "dissipated_j", "controller_duty", "drift_max_mm", "drift_final_mm", "tracking_rms_mm",
                  "force_rms_n", "felt_rms_n"):
            v = getattr(r, f)
            assert v is not None and not math.isnan(v), (f, r)
            assert math.isfinite(v) or f == "hpw_psnr_aligned", (f, r)  # +∞: raw, 0 ms, nothing lost
        assert 0.0 <= r.force_rate <= 1.0 and 0.0 <= r.position_rate <= 1.0 and 0.0 <= r.controller_duty <= 1.0
        assert (r.drift_gain is None) == (r.passivity == "none")
        if r.passivity == "none":
            assert r.dissipated_j == 0.0 and r.controller_duty == 0.0 and r.drift_max_mm == 0.0
    # contacts relative to the same dataset's raw run without delay, loss or TDPA
    for ds in ("marble_tap", "foam_drag"):
        ref = _row(study, ds, RAW, "none", 0.0)
        for r in (r for r in study.rows + study.drift if r.dataset == ds):
            if ref.contacts == 0:
                assert r.contacts_rel is None
            else:
                assert r.contacts_rel == pytest.approx(r.contacts / ref.contacts)
    assert _row(study, "marble_tap", RAW, "none", 0.0).contacts > 0
    # the figure's traces: every codec with and without TDPA on marble tapping at 100 ms
    assert sorted(study.traces) == sorted((c, p) for c in codecs for p in ("none", "tdpa"))
    n = len(tracks[0][2].time)
    assert all(len(t.felt_z) == len(t.two_port) == n for t in study.traces.values())


def test_tdpa_is_passive_and_without_it_the_delayed_loop_is_active(study):
    for r in study.rows + study.drift:
        if r.passivity == "tdpa":
            assert r.peak_generated_j < 2e-3 and r.channel_energy_j <= 2e-3, r
    for c, _, _ in passivity_codecs():
        off, on = _row(study, "marble_tap", c, "none", 100.0), _row(study, "marble_tap", c, "tdpa", 100.0)
        assert off.channel_energy_j > 0.1 and off.oscillation_n > 2 * on.oscillation_n, (off, on)
        assert on.dissipated_j > 0 and on.controller_duty > 0
    # without delay or loss the raw loop is lossless and TDPA never acts
    for ds in ("marble_tap", "foam_drag"):
        off, on = _row(study, ds, RAW, "none", 0.0), _row(study, ds, RAW, "tdpa", 0.0)
        assert on.controller_duty == 0.0 and on.dissipated_j == 0.0 and abs(on.channel_energy_j) < 1e-12
        assert on.hpw_psnr == off.hpw_psnr and on.contacts == off.contacts


def test_the_study_is_deterministic(tracks):
    a = passivity_study(tracks[:1], seed=SEED, delays=(0.0, 100.0), losses=(0.0, 0.05))
    b = passivity_study(tracks[:1], seed=SEED, delays=(0.0, 100.0), losses=(0.0, 0.05))
    assert jsonio.dumps(a.rows) == jsonio.dumps(b.rows) and jsonio.dumps(a.drift) == jsonio.dumps(b.drift)


def test_the_reported_tdpa_defaults_are_the_cores(tracks):
    name, material, track = tracks[0]
    pc, fc = tp.codec("pd", 0.1), tp.codec("pd", 0.1)
    ch = {"forward": tp.Channel(delay_ms=50.0, seed=SEED), "backward": tp.Channel(delay_ms=50.0, seed=SEED + 1)}
    default = tp.run_loop(track, material, position_codec=pc, force_codec=fc, hand="light", passivity="tdpa", **ch)
    given = tp.run_loop(track, material, position_codec=pc, force_codec=fc, hand="light", passivity="tdpa",
                        tdpa=tp.Tdpa(**TDPA_DEFAULTS), **ch)
    assert default["metrics"] == given["metrics"]


def test_results_are_strict_json_and_skipped_leaves_empty_parts(study):
    part = Passivity().results(study)
    assert set(part) == {"passivity", "passivity_drift", "passivity_config"}
    doc = json.loads(jsonio.dumps(part))  # strict: no bare Infinity, no NaN
    assert prose_check.strict_json(jsonio.dumps(part)) == doc
    for row, out in zip(part["passivity"], doc["passivity"], strict=True):
        assert isinstance(row, PassivityRow) and list(out) == [f.name for f in dataclasses.fields(row)]
        if row.hpw_psnr_aligned == math.inf:
            assert out["hpw_psnr_aligned"] == "inf"
    skipped = Passivity().results(None)
    assert set(skipped) == set(part) and all(v in ([], {}) for v in skipped.values())


def test_the_reading_reads_its_numbers_from_the_table(study, tmp_path):
    md, results = _render(study, tmp_path)
    assert prose_check.check(tmp_path) == []  # every number of every sentence is in results.json
    text = md.split("**How to read it**", 1)[1]
    for c, _, _ in passivity_codecs():
        off, on = _row(study, "marble_tap", c, "none", 100.0), _row(study, "marble_tap", c, "tdpa", 100.0)
        assert f"{off.channel_energy_j:.2f} J ({c})" in text
        assert f"{off.oscillation_n:.2f} N ({c})" in text and f"{on.oscillation_n:.2f} N ({c})" in text
        assert f"{on.contacts} ({c})" in text
        assert f"{off.hpw_psnr_aligned:.1f} → {on.hpw_psnr_aligned:.1f} dB ({c})" in text
    raw0 = _row(study, "marble_tap", RAW, "tdpa", 0.0)
    assert f"duty {100 * raw0.controller_duty:.1f} %" in text
    # not hard-coded: change a row and the sentence follows
    r = _row(study, "marble_tap", RAW, "none", 100.0)
    saved = r.oscillation_n
    try:
        r.oscillation_n = 12.3456
        md2, _ = _render(study, tmp_path)
        assert "12.35 N (raw)" in md2 and "12.35 N (raw)" not in md
        assert prose_check.check(tmp_path) == []
    finally:
        r.oscillation_n = saved


def test_the_markdown_renders(study, tmp_path):
    md, _ = _render(study, tmp_path)
    lines = md.splitlines()
    assert lines[0] == "## Time-domain passivity in the closed loop (issue 15)"
    assert [h for h in lines if h.startswith("### ")] == [
        "### marble_tap, light grip", "### foam_drag, light grip",
        "### Drift compensation: marble_tap, 100 ms, no loss, TDPA"]
    # every table row has its header's number of cells
    tables, cur = [], []
    for line in lines + [""]:
        if line.startswith("|"):
            cur.append(line)
        elif cur:
            tables.append(cur)
            cur = []
    assert len(tables) == 3
    for t in tables:
        width = t[0].count("|")
        assert all(line.count("|") == width for line in t) and set(t[1]) <= set("|-")
    # the subset shown: delays 0 and 100 of this grid without loss, and 100 ms at 5 % (per codec and setting)
    assert len(tables[0]) == 2 + 4 * 2 * 3 and len(tables[2]) == 2 + 4 * 2
    assert "Hannaford & Ryu 2002" in md and "Deng 2023" in md and "no passivity study" in md
    assert "Xu, Schuwerk, Cizmeci & Steinbach 2016" in md and "Mechatronics 20(7)" in md and "Presence 19(5)" in md


def test_the_figures_are_written(study, tmp_path):
    (tmp_path / "figures").mkdir()
    ctx = Context(tmp_path, SECONDS, SEED, True, (), [], [])
    figs = Passivity().figures(study, ctx)
    assert [f for f, _ in figs] == ["passivity_marble_tap.png", "passivity_delay.png"]
    for f, _ in figs:
        assert (tmp_path / "figures" / f).stat().st_size > 5000


def test_the_section_is_registered():
    assert "passivity" in SECTIONS and SECTIONS.index("passivity") == SECTIONS.index("udp") + 1
    assert _SECTION_ORDER.index("passivity") == _SECTION_ORDER.index("udp") + 1
    assert "passivity" in _FIGURE_ORDER
    assert [s.name for s in STUDIES].count("passivity") == 1
    assert Passivity().skipped().startswith("## Time-domain passivity in the closed loop")
