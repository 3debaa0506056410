"""The simulator through the binding: seeded, bit-identical, plausible, documented."""

import numpy as np
import pytest

import kinred_rs as kr


def test_same_seed_same_bits_other_seed_differs():
    a = kr.simulate("ceramic", "tap", 3.0, seed=11)
    b = kr.simulate("ceramic", "tap", 3.0, seed=11)
    c = kr.simulate("ceramic", "tap", 3.0, seed=12)
    for s in ("time", "force", "velocity", "position"):
        assert getattr(a, s).tobytes() == getattr(b, s).tobytes()
    assert a.force.tobytes() != c.force.tobytes()


@pytest.mark.parametrize("material", kr.MATERIALS)
@pytest.mark.parametrize("motion", kr.MOTIONS)
def test_every_dataset_is_plausible(material, motion):
    rec = kr.simulate(material, motion, 20.0, seed=0)
    assert len(rec) == 20000
    np.testing.assert_allclose(np.diff(rec.time), 1e-3, atol=1e-12)
    f = np.linalg.norm(rec.force, axis=1)
    assert np.all(np.isfinite(rec.force)) and f.max() <= 3.3 + 0.02
    contact = np.mean(f > 0)
    assert contact > (0.5 if motion == "tap" else 0.8)
    # velocity is the backward difference of the measured position (eq. 3.1)
    v = np.vstack([np.zeros((1, 3)), np.diff(rec.position, axis=0) / 1e-3])
    np.testing.assert_allclose(rec.velocity, v, atol=1e-9)
    lateral = np.linalg.norm(rec.force[:, :2], axis=1).mean()
    normal = np.abs(rec.force[:, 2]).mean()
    if motion == "tap":
        assert lateral < 0.5 * normal  # tapping: mostly z force
    else:
        assert lateral > 0.2 * normal  # dragging: friction matters
    assert rec.header and any("seed" in h for h in rec.header)


def test_round_trip_through_the_thesis_format(tmp_path):
    rec = kr.simulate("wood", "drag", 2.0, seed=5)
    kr.write_recording(rec, tmp_path / "w.txt")
    back = kr.read_recording(tmp_path / "w.txt")
    np.testing.assert_allclose(back.time, rec.time, atol=1e-9)
    for s in ("force", "velocity", "position"):
        np.testing.assert_allclose(getattr(back, s), getattr(rec, s), atol=1e-6)
    assert back.header[: len(rec.header)] == rec.header


def test_bad_simulator_arguments():
    with pytest.raises(kr.ConfigError, match="material"):
        kr.simulate("steel", "tap", 1.0)
    with pytest.raises(kr.ConfigError, match="motion"):
        kr.simulate("foam", "poke", 1.0)
    with pytest.raises(kr.ConfigError, match="seconds"):
        kr.simulate("foam", "tap", -1.0)
    with pytest.raises(kr.ConfigError, match="seconds"):
        kr.simulate("foam", "tap", float("nan"))
