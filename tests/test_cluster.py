"""The clustering codecs (core `cluster`, kinred_rs.cluster) against independent numpy
computations, scikit-learn's own predict and metrics, and the CLI.

scikit-learn and scipy are imported plainly: without them this module fails to import and the
run fails."""

import json

import numpy as np
import pytest
import scipy.cluster.hierarchy as sch
from cli_run import kinred as _cli
from sklearn.cluster import AgglomerativeClustering, KMeans
from sklearn.metrics import calinski_harabasz_score, davies_bouldin_score, silhouette_score

import kinred_rs as kr
from kinred_rs import cluster as cl


def numpy_block_codec(x, labels, block, sent, receiver):
    """The block codec written out plainly (receivers centroid and hold)."""
    flags, recon = [], []
    last = None
    for start in range(0, len(x), block):
        xs, ls = x[start : start + block], labels[start : start + block]
        ks = sorted(set(ls.tolist()), key=lambda c: (-np.sum(ls == c), c))
        top = set(ks[:sent])
        for i, (v, lab) in enumerate(zip(xs, ls, strict=True)):
            s = bool(lab in top) or (start == 0 and i == 0 and receiver != "centroid")
            flags.append(s)
            if s:
                last = v
                recon.append(v)
            elif receiver == "centroid":
                recon.append(xs[ls == lab].mean(axis=0))
            else:
                recon.append(last)
    return np.array(flags), np.array(recon)


@pytest.fixture(scope="module")
def force():
    return np.ascontiguousarray(kr.simulate("foam", "tap", 6.0, seed=3).force)


@pytest.mark.parametrize("method", cl.METHODS)
@pytest.mark.parametrize("receiver", ["centroid", "hold"])
def test_block_codec_against_numpy(force, method, receiver):
    x = force[:2500]  # two full blocks and a short one
    codec = cl.BlockClusterCodec(method, 5, 2, block=1000, receiver=receiver)
    r = codec.encode(x)
    flags, recon = numpy_block_codec(x, codec.labels_, 1000, 2, receiver)
    np.testing.assert_array_equal(r.flags, flags)
    np.testing.assert_allclose(r.reconstruction, recon, rtol=1e-12, atol=1e-15)
    unsent_per_block = [len(set(codec.labels_[s : s + 1000].tolist())) - 2 for s in (0, 1000, 2000)]
    skipped = [int(np.sum(~flags[s : s + 1000])) for s in (0, 1000, 2000)]
    if receiver == "centroid":
        pairs = zip(skipped, unsent_per_block, strict=True)
        want_index = sum(s * int(np.ceil(np.log2(u))) if u > 1 else 0 for s, u in pairs)
        assert r.index_bits == want_index
        assert r.centroids_sent == sum(unsent_per_block)
        assert r.bits == (int(flags.sum()) + r.centroids_sent) * 3 * 8 + want_index
    else:
        assert (r.index_bits, r.centroids_sent) == (0, 0)
        assert r.bits == int(flags.sum()) * 3 * 8 and r.packets == int(flags.sum())


def test_hierarchical_labels_are_scikit_learns_average_linkage(force):
    x = force[:600]
    ours = cl.fit_labels(x, "hierarchical", 6)
    theirs = AgglomerativeClustering(n_clusters=6, linkage="average").fit(x).labels_
    # the same partition (label numbers differ)
    pairs = set(zip(ours.tolist(), theirs.tolist(), strict=True))
    assert len(pairs) == 6 == len(set(ours.tolist()))
    assert len(set(sch.fcluster(sch.linkage(x, "average"), 6, "maxclust").tolist())) == 6


def test_streaming_assignment_equals_scikit_learn_predict(force):
    km = KMeans(n_clusters=7, n_init=4, random_state=0).fit(force[:3000])
    book = kr.Codebook(np.ascontiguousarray(km.cluster_centers_), [True] * 7)
    probe = np.ascontiguousarray(force[3000:])
    ours = book.assign(probe)
    theirs = km.predict(probe)
    d = ((probe[:, None, :] - km.cluster_centers_[None]) ** 2).sum(-1)
    differ = np.flatnonzero(ours != theirs)
    # where they differ, the two centroids are equally near to within rounding
    for i in differ:
        assert abs(d[i, ours[i]] - d[i, theirs[i]]) <= 1e-12 * max(d[i].max(), 1e-300)
    assert len(differ) <= len(probe) // 1000
    for row, want in zip(probe[:100], ours[:100], strict=True):
        assert book.assign_one(row) == want
        assert book.assign_one(tuple(row)) == want


def test_streaming_codec_fit_save_load(tmp_path, force):
    codec = cl.StreamingClusterCodec("kmeans", 7, 2, signal="force").fit(force[:3000])
    book = codec.codebook_
    assert book.num_clusters == 7 and sum(book.sent) == 2 and book.signal == "force"
    path = tmp_path / "book.json"
    codec.save(path)
    again = cl.StreamingClusterCodec.load(path)
    np.testing.assert_array_equal(again.codebook_.centroids, book.centroids)
    assert again.codebook_.sent == book.sent
    x = np.ascontiguousarray(force[3000:])
    r = again.encode(x)
    clusters = codec.predict(x)
    sent = np.array(book.sent)[clusters]
    np.testing.assert_array_equal(r.flags, sent)
    np.testing.assert_array_equal(r.reconstruction[~sent], book.centroids[clusters[~sent]])
    np.testing.assert_array_equal(r.reconstruction[sent], x[sent])
    assert r.index_bits == int((~sent).sum()) * 3  # 5 unsent clusters: 3 bits each
    # the two largest training clusters are the sent ones
    sizes = np.bincount(codec.predict(force[:3000]), minlength=7)
    assert set(np.flatnonzero(book.sent)) == set(np.argsort(-sizes, kind="stable")[:2])


@pytest.mark.parametrize("receiver", ["centroid", "hold", "folp"])
def test_streaming_objects_equal_the_whole_signal_run(force, receiver):
    book = cl.StreamingClusterCodec("kmeans", 6, 2).fit(force[:2000]).codebook_
    x = np.ascontiguousarray(force[2000:3500])
    flags, clusters, recon, _ = kr.codebook_codec(x, book, receiver)
    enc, dec = kr.ClusterEncoder(book, receiver), kr.ClusterDecoder(book, receiver)
    for i, row in enumerate(x):
        sent, c = enc.push(row)
        assert (sent, c) == (bool(flags[i]), int(clusters[i]))
        shown = dec.decode(row if sent else None, None if sent else c)
        np.testing.assert_array_equal(shown, recon[i])
    with pytest.raises(kr.InputError):
        enc.push(row[:2])
    if receiver == "centroid":
        with pytest.raises(kr.ConfigError, match="cluster"):
            dec.decode(None, 99)
        with pytest.raises(kr.ConfigError, match="index"):
            dec.decode()


def test_scores_match_scikit_learn_and_the_rule_finds_blobs(rng):
    centres = np.array([[0, 0], [10, 0], [0, 10], [10, 10], [5, 20]], float)
    x = np.concatenate([c + 0.5 * rng.normal(size=(200, 2)) for c in centres])
    x = x[rng.permutation(len(x))]
    scores = cl.k_scores(x, "kmeans", ks=range(2, 13), block=1000, blocks=1)
    labels = cl.fit_labels(x, "kmeans", 5)
    i = scores["k"].index(5.0)
    assert scores["sc"][i] == pytest.approx(silhouette_score(x, labels))
    assert scores["chi"][i] == pytest.approx(calinski_harabasz_score(x, labels))
    assert scores["dbi"][i] == pytest.approx(davies_bouldin_score(x, labels))
    centre_of = np.stack([x[labels == c].mean(0) for c in range(5)])
    assert scores["inertia"][i] == pytest.approx(float(((x - centre_of[labels]) ** 2).sum()))
    chosen = cl.choose_k(scores)
    assert chosen["k"] == 5 and chosen["elbow"] <= 5 <= chosen["range"][1]
    assert cl.choose_k(cl.k_scores(x, "hierarchical", ks=range(2, 13), blocks=1))["k"] == 5


def test_bad_input_and_documented_behaviour(tmp_path, force):
    with pytest.raises(kr.ConfigError, match="clusters"):
        cl.BlockClusterCodec("kmeans", 50, 2, block=40).encode(force[:100])
    with pytest.raises(kr.ConfigError, match="sent"):
        cl.BlockClusterCodec("kmeans", 3, 4).encode(force[:100])
    with pytest.raises(kr.ConfigError, match="method"):
        cl.BlockClusterCodec("dbscan", 3, 1).encode(force[:100])
    with pytest.raises(kr.ConfigError, match="receiver"):
        kr.block_cluster_codec(force[:10], np.zeros(10, np.int64), 5, 1, "nearest")
    with pytest.raises(kr.InputError, match="label"):
        kr.block_cluster_codec(force[:10], -np.ones(10, np.int64), 5, 1)
    with pytest.raises(kr.InputError, match="non-finite"):
        bad = force[:100].copy()
        bad[3, 1] = np.nan
        cl.BlockClusterCodec("kmeans", 3, 1).encode(bad)
    # a block of identical samples: one cluster (fewer distinct rows than K), every sample on it
    same = np.tile([0.5, -0.2, 1.0], (300, 1))
    for method in cl.METHODS:
        r = cl.BlockClusterCodec(method, 6, 2, block=100).encode(same)
        assert r.flags.all()
        r = cl.BlockClusterCodec(method, 6, 0, block=100).encode(same)
        assert not r.flags.any() and r.centroids_sent == 3 and r.index_bits == 0
        np.testing.assert_array_equal(r.reconstruction, same)
    # codebook files with mismatched dimensions, a wrong kind, truncation
    good = {"kind": "kinred.codebook", "format_version": 1, "dim": 3, "centroids": [[0, 0, 0], [1, 1, 1]],
            "sent": [True, False]}
    for change, field in [({"dim": 2}, "centroids[0]"), ({"sent": [True]}, "sent"), ({"kind": "x"}, "kind"),
                          ({"centroids": [[0, 0, 0], [1, 1]]}, "centroids[1]"),
                          ({"centroids": [[0, 0, 0], [1, 1, "a"]]}, "centroids[1][2]")]:
        p = tmp_path / "b.json"
        p.write_text(json.dumps({**good, **change}))
        with pytest.raises(kr.WeightsError, match=field.replace("[", r"\[").replace("]", r"\]")):
            kr.Codebook.load(p)
    p.write_text(json.dumps(good)[:-10])
    with pytest.raises(kr.WeightsError, match="truncated"):
        kr.Codebook.load(p)
    book = kr.Codebook.from_json(json.dumps(good))
    with pytest.raises(kr.InputError, match="takes 3 values"):
        book.assign(np.zeros((4, 2)))
    with pytest.raises(kr.InputError, match="takes 3 values"):
        book.assign_one([1.0, 2.0])
    with pytest.raises(kr.InputError, match="non-finite"):
        book.assign_one([1.0, np.inf, 2.0])
    with pytest.raises(FileNotFoundError):
        kr.Codebook.load(tmp_path / "missing.json")


def test_cli_codecs_and_codebook(tmp_path):
    rec = tmp_path / "foam.txt"
    _cli("simulate", "--material", "foam", "--motion", "tap", "--seconds", "4", "--seed", "1", "-o", rec, "--quiet")
    d = json.loads(_cli("evaluate", rec, "--codec", "kmeans", "--clusters", "6", "--sent", "2", "--json").stdout)
    want = kr.evaluate(kr.read_recording(rec), codec="kmeans", clusters=6, sent=2)
    assert d == want and d["clusters"] == 6 and d["form"] == "block" and 0 < d["rate"] < 1
    assert d["packet_rate"] == 1.0  # the centroid receiver sends an index for every skipped sample
    d = json.loads(_cli("evaluate", rec, "--codec", "hierarchical", "--signal", "velocity", "--receiver", "hold",
                        "--json").stdout)
    assert (d["clusters"], d["sent"]) == (10, 4) and d["packet_rate"] == d["rate"]
    book = tmp_path / "book.json"
    _cli("train", "codebook", rec, "--signal", "force", "--clusters", "7", "--sent", "2", "-o", book, "--quiet")
    d = json.loads(_cli("evaluate", rec, "--codec", "kmeans", "--codebook", book, "--json").stdout)
    assert d["form"] == "streaming" and d["clusters"] == 7
    out = tmp_path / "enc.npz"
    _cli("encode", rec, "--codec", "kmeans", "-o", out, "--quiet")
    assert set(np.load(out).files) >= {"flags", "reconstruction"}
    book.write_text('{"kind": "kinred.codebook", "format_version": 1, "dim": 2, "centroids": [[0, 0]], "sent": [true]}')
    p = _cli("evaluate", rec, "--codec", "kmeans", "--codebook", book, ok=False)
    assert p.stderr.count("\n") == 1 and "kinred: error:" in p.stderr and "2-D" in p.stderr
    p = _cli("evaluate", rec, "--codec", "kmeans", "--clusters", "5000", ok=False)
    assert p.stderr.count("\n") == 1 and "clusters" in p.stderr
