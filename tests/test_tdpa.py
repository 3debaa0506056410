"""Time-domain passivity in the closed loop (issue 15): the observers' books against a numpy
recomputation from the logged signals, the controllers' laws, passivity under delay, loss,
reordering and duplicates, the zero-delay identity, the energy field of the packet, the UDP pair
with ``--passivity tdpa`` and the errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_teleop import _serve, kinred

import kinred_rs as kr
from kinred_rs import teleop as T
from kinred_rs.recording import simulate

TS = 1e-3


def _bad(seed: int, delay: float = 100.0) -> T.Channel:
    return T.Channel(delay_ms=delay, jitter_ms=2.0, loss=0.1, reorder=0.1, reorder_gap_ms=4.0, duplicate=0.1,
                     seed=seed)


@pytest.fixture(scope="module")
def tap() -> kr.Recording:
    return simulate("marble", "tap", 8.0, 5)


@pytest.fixture(scope="module")
def logged(tap):
    return T.run_loop(tap, "marble", position_codec=T.codec("pd", 0.1), force_codec=T.codec("pd", 0.1),
                      forward=_bad(1), backward=_bad(2), hand="light", passivity="tdpa")


def _books(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative input and output of a port's per-tick energies."""
    return np.cumsum(np.where(e > 0, e, 0.0)), np.cumsum(np.where(e < 0, -e, 0.0))


def test_the_observers_books_are_the_logged_signals_energy(logged):
    # Recomputed here from what each side applied: the OP's force shown against the master's
    # step, the TOP's force of the previous tick against its reference's step (docs/teleop.md).
    r, e = logged, logged["energy"]
    felt, master, force, command = r["felt"], r["master"], r["force"], r["command"]
    e_m = np.zeros(len(felt))
    e_m[1:] = -np.einsum("ij,ij->i", felt[1:], np.diff(master, axis=0))
    op_in, op_out = _books(e_m)
    first = r["stats"]["first_command"]
    e_s = np.zeros(len(felt))
    e_s[first + 1:] = np.einsum("ij,ij->i", force[first:-1], np.diff(command[first:], axis=0))
    top_in, top_out = _books(e_s)
    for name, ours in (("op_input", op_in), ("op_output", op_out), ("top_input", top_in), ("top_output", top_out)):
        np.testing.assert_allclose(e[name], ours, rtol=1e-9, atol=1e-12, err_msg=name)
    assert op_in[-1] > 1e-3 and top_out[-1] > 1e-4, "energy flowed"
    np.testing.assert_allclose(e["two_port"], op_in - op_out + top_in - top_out, atol=1e-12)


def test_the_controllers_follow_their_laws(logged):
    r, e = logged, logged["energy"]
    alpha, felt, decoded = e["alpha"], r["felt"], e["decoded_force"]
    quiet = alpha == 0
    assert quiet.mean() > 0.2 and (~quiet).sum() > 50, "the OP controller both rested and acted"
    np.testing.assert_array_equal(felt[quiet], decoded[quiet])
    # in deficit the OP shows a damper on the master's last velocity, or nothing to a still hand
    v_last = np.zeros_like(felt)
    v_last[2:] = np.diff(r["master"], axis=0)[:-1] / TS
    damped = (~quiet) & np.isfinite(alpha)
    np.testing.assert_allclose(felt[damped], -alpha[damped, None] * v_last[damped], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(felt[np.isinf(alpha)], 0.0)
    assert np.all(alpha[damped] <= 100.0 + 1e-9), "the damper is capped at 100 N s/m"
    # the TOP's reference = the command moved by the drift; the budget holds at every tick
    assert np.all(e["top_peer"] - e["top_output"] >= -1e-12)
    assert np.all(np.diff(e["top_peer"]) >= 0) and np.all(np.diff(e["op_peer"]) >= 0)
    assert np.all(e["top_peer"] <= e["op_input"] - e["op_kept"] + 1e-15)
    assert np.abs(e["drift"]).max() > 1e-5, "the admittance controller moved the reference"


@pytest.mark.parametrize("force", ["raw", "pd", "pd:predictor=folp", "lstm"])
def test_tdpa_keeps_the_two_port_passive_under_delay_loss_reordering_and_duplicates(tap, force):
    position = T.codec("raw") if force == "raw" else T.codec("pd", 0.1)
    fc = T.codec(force, 0.1 if force.startswith("pd") else None, signal="force")
    common = dict(position_codec=position, force_codec=fc, forward=_bad(3), backward=_bad(4), hand="light")
    off = T.run_loop(tap, "marble", **common)
    on = T.run_loop(tap, "marble", passivity="tdpa", **common)
    assert off["metrics"]["channel_energy_j"] > 0.01, off["metrics"]
    two_port = on["energy"]["two_port"]
    assert two_port.min() >= -2e-3 and on["metrics"]["peak_generated_j"] == pytest.approx(-two_port.min())
    # the felt force stops buzzing and the hand stops being thrown about
    assert on["metrics"]["oscillation_n"] < 0.5 * off["metrics"]["oscillation_n"], (off["metrics"], on["metrics"])
    assert on["metrics"]["tracking_rms_mm"] < 0.5 * off["metrics"]["tracking_rms_mm"]
    assert on["metrics"]["finite"]


def test_at_zero_delay_raw_tdpa_never_acts_and_changes_nothing(tap):
    for hand in ("track", "light"):
        off = T.run_loop(tap, "marble", hand=hand)
        on = T.run_loop(tap, "marble", hand=hand, passivity="tdpa")
        for k in ("master", "command", "probe", "force", "felt"):
            np.testing.assert_array_equal(on[k], off[k], err_msg=k)
        assert on["metrics"]["controller_duty"] == 0.0
        assert off["metrics"]["controller_duty"] == 0.0 and off["metrics"]["dissipated_j"] == 0.0


def test_the_work_on_the_hand_is_the_force_shown_times_the_step(tap):
    r = T.run_loop(tap, "marble", forward=T.Channel(delay_ms=50), backward=T.Channel(delay_ms=50, seed=1),
                   hand="light")
    work = float(np.sum(r["felt"][1:] * np.diff(r["master"], axis=0)))
    assert r["metrics"]["hand_work_j"] == pytest.approx(work, rel=1e-9)
    assert work > 0.1, "a delayed channel hands a light grip energy"


def test_the_energy_field_round_trips_and_bad_energies_are_refused():
    plain = kr.write_packet("pd", 3, 3000, [1.0, 2.0, 3.0])
    rich = kr.write_packet("pd", 3, 3000, [1.0, 2.0, 3.0], energy=0.25)
    assert plain[2] == 1 and rich[2] == 2 and len(rich) == len(plain) + 8
    h, v = kr.read_packet(rich)
    assert h.energy == 0.25 and v == (1.0, 2.0, 3.0)
    assert kr.read_packet(plain)[0].energy is None
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(kr.PacketError, match="energy"):
            kr.write_packet("pd", 3, 3000, [1.0, 2.0, 3.0], energy=bad)
    future = bytearray(rich)
    future[2] = 3
    with pytest.raises(kr.PacketError, match="version"):
        kr.read_packet(bytes(future))


def test_bad_passivity_settings_are_one_clear_error(tap):
    short = simulate("marble", "tap", 0.2, 0)
    with pytest.raises(kr.ConfigError, match="passivity"):
        T.run_loop(short, "marble", passivity="bogus")
    with pytest.raises(kr.ConfigError, match="max_damping"):
        T.run_loop(short, "marble", passivity="tdpa", tdpa=T.Tdpa(max_damping=-1.0))
    with pytest.raises(kr.ConfigError, match="energy_step_j"):
        T.run_loop(short, "marble", passivity="tdpa", tdpa=T.Tdpa(energy_step_j=0.0))
    with pytest.raises(kr.ConfigError, match="passivity"):
        T.run_loop(short, "marble", tdpa=T.Tdpa(drift_gain=1.0))
    with pytest.raises(kr.ConfigError, match="hand"):
        T.run_loop(short, "marble", hand="heavy")


def test_the_udp_pair_with_tdpa_accounts_for_every_packet_and_reports_energy():
    lossy = ["--loss", "0.1", "--delay-ms", "20", "--jitter-ms", "1", "--reorder", "0.05", "--duplicate", "0.05",
             "--passivity", "tdpa"]
    top, addr = _serve("--material", "marble", "--channel-seed", "1", *lossy)
    op = kinred("run-op", "--connect", addr, "--material", "marble", "--motion", "tap", "--seconds", "3",
                "--hand", "light", "--json", "--channel-seed", "2", *lossy)
    out, err = top.communicate(timeout=30)
    assert top.returncode == 0, err
    o, t = json.loads(op.stdout), json.loads(out.strip().splitlines()[-1])
    for tx, rx in ((o, t), (t, o)):
        assert rx["peer_sent"] == tx["sent"]
        received = rx["received"]["accepted"] + rx["received"]["stale"]
        assert tx["sent"] == received + tx["channel"]["lost"], (tx, rx)
        assert tx["channel"]["lost"] > 0 and rx["received"]["malformed"] == 0
        # what each end holds of the other's energy is what the other reported, never more
        assert 0 < rx["energy"]["peer_input_j"] <= tx["energy"]["input_j"] + 1e-12
        assert tx["passivity"] == "tdpa"
    # energy flowed through the hand and the TOP never let out more than it was sent
    assert o["energy"]["input_j"] > 1e-4
    assert t["energy"]["output_j"] <= t["energy"]["peer_input_j"] + 1e-12


def test_ends_that_disagree_on_passivity_fail_with_one_line_saying_so():
    top, addr = _serve("--wait", "1.5", "--passivity", "tdpa")
    op = kinred("run-op", "--connect", addr, "--seconds", "0.3", "--wait", "0.3", ok=False)
    _, err = top.communicate(timeout=30)
    assert top.returncode == 2 and err.strip().count("\n") == 0
    assert "no packet from an operator" in err and "passivity" in err, err
    assert op.returncode == 2 and op.stderr.strip().count("\n") == 0


def test_the_summary_prints_the_energy_figures():
    top, addr = _serve("--passivity", "tdpa")
    op = kinred("run-op", "--connect", addr, "--seconds", "0.5", "--passivity", "tdpa")
    out, err = top.communicate(timeout=30)
    assert top.returncode == 0, err
    assert "energy mJ (passivity tdpa): in" in op.stdout, op.stdout
    assert json.loads(out.strip().splitlines()[-1])["energy"]["input_j"] >= 0.0


@pytest.mark.parametrize("material", ["marble", "ceramic"])
def test_the_light_grip_goes_unstable_under_delay_and_tdpa_holds_it(material):
    track = simulate(material, "tap", 10.0, 0)
    still = T.run_loop(track, material, hand="light")["metrics"]
    for delay in (50.0, 200.0):
        ch = dict(forward=T.Channel(delay_ms=delay), backward=T.Channel(delay_ms=delay, seed=1), hand="light")
        off = T.run_loop(track, material, **ch)["metrics"]
        on = T.run_loop(track, material, passivity="tdpa", **ch)["metrics"]
        # without TDPA: joules made by the channel, a buzzing force, a hand thrown about
        assert off["channel_energy_j"] > 1.0 and off["oscillation_n"] > 5 * still["oscillation_n"], off
        assert off["tracking_rms_mm"] > 10.0, off
        # with it: passive, quiet, the hand on its track within millimetres
        assert on["channel_energy_j"] < 1e-3 and on["peak_generated_j"] < 1e-3, on
        assert on["oscillation_n"] < 0.3 * off["oscillation_n"] and on["tracking_rms_mm"] < 10.0, on
