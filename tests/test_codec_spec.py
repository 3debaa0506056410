"""The one codec vocabulary (core ``codec_spec``): text and JSON forms, older names, the
catalogue, and the one evaluation call (core ``evaluate``) against independent numpy sums."""

import json
import pickle

import numpy as np
import pytest
from cli_run import kinred

import kinred_rs as kr
from kinred_rs import teleop as tp

SPECS = ["raw", "pd", "pd:k=0.05,predictor=folp,magnitude=current,comparison=tum,floor=0.001",
         "lstm:mode=streaming,receiver=folp,alpha=0.15", "cluster:method=hierarchical,clusters=14,sent=4",
         "cluster:receiver=hold,codebook=book.json", "pca:dims=2,quantize=true", "sae:block=250",
         "umap:dims=3,train=2000", "predictive:predictor=folp,alpha=0.02,k_command=0.2"]


@pytest.mark.parametrize("text", SPECS)
def test_text_json_and_pickle_round_trip(text):
    s = kr.CodecSpec(text)
    assert str(s) == text
    assert kr.CodecSpec(str(s)) == s
    assert kr.CodecSpec(s.to_json()) == s
    assert kr.CodecSpec(json.dumps(s.to_json())) == s
    assert pickle.loads(pickle.dumps(s)) == s
    assert hash(kr.CodecSpec(text)) == hash(s)
    assert set(s.to_json()) == {"codec", *s.params}


@pytest.mark.parametrize("old, new", [("pd-folp", "pd:predictor=folp"), ("pd-zoh", "pd"),
                                      ("lstm-folp", "lstm:receiver=folp"), ("kmeans", "cluster"),
                                      ("hierarchical", "cluster:method=hierarchical"),
                                      ("cluster-folp", "cluster:receiver=folp"), ("gbdt", "predictive")])
def test_older_names_keep_working(old, new):
    assert kr.CodecSpec(old) == kr.CodecSpec(new)
    assert str(kr.CodecSpec(old)) == new


def test_replace_and_packet_ids():
    s = kr.CodecSpec("pd").replace(k=0.05, predictor="folp", floor=None)
    assert str(s) == "pd:k=0.05,predictor=folp" and s.packet_id == "pd-folp"
    assert kr.CodecSpec("pca:quantize=true").replace(quantize=False) == kr.CodecSpec("pca")
    assert {kr.CodecSpec(n).packet_id for n in ("sae", "umap", "pca")} == {"drt"}
    # every packet id a spec gives is one the packet format knows
    for c in kr.codec_catalogue():
        header, _ = kr.read_packet(kr.write_packet(kr.CodecSpec(c["name"]).packet_id, 0, 0, [0.0, 0.0, 0.0]))
        assert header.codec == kr.CodecSpec(c["name"]).packet_id


@pytest.mark.parametrize("bad, says", [
    ("nosuch", "unknown codec"), ("pd:q=1", "pd has no parameter 'q'".replace("'", '"')),
    ("pd:k=-1", "invalid k"), ("pd:predictor=cubic", "zoh | folp"), ("pd:k", "expected key=value"),
    ("cluster:clusters=2,sent=3", "more than clusters"), ({"k": 1}, "names its"),
])
def test_a_bad_spec_is_one_config_error(bad, says):
    with pytest.raises(kr.ConfigError, match=None) as e:
        kr.CodecSpec(bad)
    assert says in str(e.value) and "\n" not in str(e.value)


def test_the_catalogue_lists_every_codec_with_its_defaults():
    cat = kr.codec_catalogue()
    assert [c["name"] for c in cat] == ["raw", "pd", "lstm", "cluster", "pca", "sae", "umap", "predictive"]
    for c in cat:
        s = kr.CodecSpec(c["name"])
        assert str(s) == c["name"]
        assert {p["name"]: p["default"] for p in c["params"]} == s.params
    assert set(kr.CODECS) == {c["name"] for c in cat}


def test_kinred_codecs_lists_them(tmp_path):
    text = kinred("codecs").stdout
    for c in kr.codec_catalogue():
        assert text.count(f"\n{c['name']}: ") + text.startswith(f"{c['name']}: ") == 1
    assert json.loads(kinred("codecs", "--json").stdout) == kr.codec_catalogue()


def test_one_evaluation_matches_numpy(foam_tap):
    x = np.ascontiguousarray(foam_tap.force)
    e = kr._kinred_rs.evaluate("pd:k=0.1", x, summary_window=500)
    flags, recon = kr.deadband_codec(x, 0.1)
    assert np.array_equal(e["flags"], flags) and np.array_equal(e["reconstruction"], recon)
    assert e["rate"] == np.mean(flags) and e["bits"] == 8 * 3 * np.count_nonzero(flags)
    err = np.linalg.norm(x - recon, axis=1)
    assert e["tracking_max"] == pytest.approx(np.max(err), rel=1e-12)
    assert e["tracking_rms"] == pytest.approx(np.sqrt(np.mean(err ** 2)), rel=1e-12)
    assert e["windows"]["window"] == 500 and e["hpw_mean"] == kr.hpw_psnr_mean(kr.hpw_psnr(x, recon))
    shown = np.linalg.norm(recon, axis=1)
    assert e["misses_outside"] == np.mean(~flags & (err > 0.1 * shown)) == 0.0


def test_lstm_misses_match_numpy(foam_tap):
    from kinred_rs.lstm import model_for

    x = np.ascontiguousarray(foam_tap.velocity)
    m = model_for("velocity", "streaming", 0.1)
    e = kr._kinred_rs.evaluate("lstm", x, model=m)
    err = np.linalg.norm(x - e["reconstruction"], axis=1)
    shown = np.linalg.norm(e["reconstruction"], axis=1)
    skipped = ~e["flags"]
    assert e["misses_outside"] == np.mean(skipped & (err > m.alpha * shown))
    ratio = np.where(shown > 0, err / np.maximum(shown, 1e-300), np.where(err > 0, np.inf, 0.0))
    assert e["misses_worst_ratio"] == pytest.approx(np.max(ratio[skipped]), rel=1e-12)
    assert e["alpha"] == m.alpha and len(e["lstm_outputs"]) == len(x)


def test_encode_takes_a_spec_text_and_the_loop_too(foam_tap):
    a = kr.encode(foam_tap, codec="pd:k=0.05,predictor=folp")
    b = kr.encode(foam_tap, codec="pd-folp", k=0.05)
    assert a.rate == b.rate and a.codec == "pd:k=0.05,predictor=folp" and b.codec == "pd-folp"
    assert kr.encode(foam_tap, codec="pd:k=0.05", k=0.2).to_dict()["k"] == 0.2  # an option wins over the text
    r = tp.run_loop(foam_tap, "foam", position_codec=tp.codec("pd:k=0.1"), force_codec=tp.codec("pd-folp"))
    r2 = tp.run_loop(foam_tap, "foam", position_codec=tp.codec("pd", 0.1),
                     force_codec=tp.codec(kr.CodecSpec("pd:predictor=folp")))
    assert np.array_equal(r["felt"], r2["felt"])
    with pytest.raises(kr.ConfigError, match="not a stream"):
        tp.run_loop(foam_tap, "foam", force_codec=tp.codec("pca"))
    with pytest.raises(kr.ConfigError, match="hold or folp receiver"):
        tp.run_loop(foam_tap, "foam", force_codec={"spec": "cluster:receiver=centroid",
                                                   "codebook": kr.Codebook(np.zeros((2, 3)), [True, False])})


def test_the_cli_takes_spec_texts(tmp_path, foam_tap):
    f = tmp_path / "foam.txt"
    kr.write_recording(foam_tap, f)
    a = json.loads(kinred("evaluate", f, "--codec", "pd:k=0.05,predictor=folp", "--json").stdout)
    b = json.loads(kinred("evaluate", f, "--codec", "pd-folp", "--k", "0.05", "--json").stdout)
    assert a["rate"] == b["rate"] and a["hpw_psnr_mean"] == b["hpw_psnr_mean"]
    p = kinred("evaluate", f, "--codec", "pd:k=oops", ok=False)
    assert p.stderr.strip() == 'kinred: error: invalid k: expected number >= 0, got "oops"'
    g = json.loads(kinred("evaluate", f, "--codec", "predictive:predictor=zoh,alpha=0.05", "--json").stdout)
    h = json.loads(kinred("evaluate", f, "--predictor", "zoh", "--alpha", "0.05", "--json").stdout)
    assert g == h and g["predictor"] == "zoh"


def test_the_codec_doc_names_every_codec_and_option():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "codecs.md").read_text()
    for c in kr.codec_catalogue():
        assert f"`{c['name']}`" in doc, c["name"]
        for p in c["params"]:
            assert f"`{p['name']}`" in doc, (c["name"], p["name"])
        for a in c["aliases"]:
            assert f"`{a['name']}`" in doc, a["name"]
