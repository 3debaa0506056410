"""The report package (issue 14): one study per section of ``--skip``, rows kept as dataclasses
with real floats, ±∞ encoded only where results.json is written, and the report's prose
reading its numbers from those rows."""

import dataclasses
import importlib
import json
import math

from kinred_rs import jsonio
from kinred_rs.prose import Facts
from kinred_rs.report import SECTIONS, STUDIES, check_sections, reproduce  # noqa: F401  (the CLI's imports)
from kinred_rs.report.common import Context, lever_datasets, simulated_datasets
from kinred_rs.report.loop import LoopRow, LoopRows
from kinred_rs.report.pd import PD, SweepRow


def test_the_studies_cover_every_section_and_pd():
    names = [s.name for s in STUDIES]
    assert sorted(names) == sorted(["pd", *SECTIONS]) and len(set(names)) == len(names)
    for s in STUDIES:
        assert s.__class__.__module__.startswith("kinred_rs.report."), s
        if s.name != "pd":
            assert s.part_of is not None or s.title, s.name  # a heading for its "Skipped" note
    # each study module is importable on its own
    for mod in ("pd", "lstm", "predictive", "cluster", "drt", "loop", "generalisation", "claims"):
        importlib.import_module(f"kinred_rs.report.{mod}")


def test_skipped_studies_leave_empty_parts_with_the_same_keys():
    for s in STUDIES:
        if s.name == "pd":
            continue
        part = s.results(None)
        assert part and all(v in ([], {}, None, False) for v in part.values()), s.name


def test_pd_rows_are_dataclasses_and_results_encode_infinity_once():
    ctx = Context(None, 1.0, 3, True, (), simulated_datasets(1.0, 3), lever_datasets())
    rows = PD().run(ctx)
    part = PD().results(rows)
    assert set(part) == {"rows", "position", "jitter"}
    assert all(isinstance(r, SweepRow) for r in part["rows"]) and len(part["rows"]) == 8 * 2 * 2 * 19 + 4 * 2 * 19
    assert all(dataclasses.is_dataclass(r) for r in part["position"] + list(part["jitter"].values()))
    doc = json.loads(jsonio.dumps(part))  # strict: a bare Infinity would be refused
    for row, out in zip(part["rows"], doc["rows"], strict=True):
        assert list(out) == [f.name for f in dataclasses.fields(row)]
        for f in dataclasses.fields(row):
            v = getattr(row, f.name)
            assert not isinstance(v, str) or f.name in ("dataset", "kind", "material", "motion", "signal", "codec")
            if isinstance(v, float) and math.isinf(v):
                assert out[f.name] == ("inf" if v > 0 else "-inf")
        if math.isinf(row.hpw_windows["median"]):
            assert out["hpw_windows"]["median"] in ("inf", "-inf")


def test_a_row_with_infinity_reaches_json_and_prose_as_inf():
    row = LoopRow("marble_tap", "raw", 0.0, 0.0, 1.0, 1.0, 40.2, math.inf, 0.19, 0.34, True, 1.0, 0, 0)
    results = {"loop": [row]}
    from kinred_rs.report.loop import Loop

    results.update(Loop().results(LoopRows(["marble_tap"], [row], True)))
    assert results["loop"][0] is row and row.hpw_psnr_aligned == math.inf  # the row keeps its float
    facts = Facts(results)
    assert facts(row, "hpw_psnr_aligned", "db") == "+∞" and facts(row, "hpw_psnr", "db") == "40.2"
    assert facts.record()[0]["path"] == ["loop", 0, "hpw_psnr_aligned"]
    doc = json.loads(jsonio.dumps(results))
    assert doc["loop"][0]["hpw_psnr_aligned"] == "inf" and doc["loop_exact"] is True
    assert jsonio.decode(doc)["loop"][0]["hpw_psnr_aligned"] == math.inf
