"""The shadow twin's session (twin.experiments.shadow.ShadowSession) fed a twin run's log row by row, as a live
run feeds it: it waits during the hold, starts from the estimated lean, places the hand's release from the
estimate, and then follows the run's object (the run's own truth, which the session never reads). The live path
(its own process beside `rockwalk run`) is tests/bridge/test_live_run.py's."""
from __future__ import annotations

import math

import numpy as np
import pytest

from twin.experiments.replay import run_gait, run_imu, run_scene
from twin.experiments.shadow import COLUMNS, HOLD_LOOKBACK, ShadowSession
from twin.runs.folder import RunFolder


def test_the_shadow_session_follows_a_run_from_its_log(twin_run):
    run = RunFolder(twin_run)
    s = run.signals
    t = np.asarray(s["t"], dtype=float)
    gait = run_gait(run)
    period = float(np.median(np.diff(t)))
    ses = ShadowSession(gait, start_xy=run.config["start_xy"], period=period, scene=run_scene(run, gait),
                        imu=run_imu(run))
    events = sorted(run.events, key=lambda e: e["t"])
    j, out, produced = 0, [], []
    try:
        for k in range(len(t)):
            while j < len(events) and events[j]["t"] <= t[k] + 1e-12:  # a period's events come before its row
                e = events[j]
                ses.event(e["event"], e["t"], {x: e[x] for x in ("t_start", "duration") if x in e})
                j += 1
            rows = ses.row(t[k], [s[f"q{i}"][k] for i in range(6)], s["phase"][k], s["est_phi"][k])
            produced.append(len(rows))
            out += rows
    finally:
        ses.close()
    # every row once, in order; none while the hand holds and the shadow waits HOLD_LOOKBACK behind
    assert [r["t"] for r in out] == list(t) and set(out[0]) == {"t", *COLUMNS}
    first = int(np.nonzero(produced)[0][0])
    assert t[first] - t[0] >= HOLD_LOOKBACK - 1e-9
    seen = float(run.events_of("release")[0]["t"])
    catch_up = int(np.searchsorted(t, seen))
    assert produced[catch_up] > 1 and all(n == 1 for n in produced[catch_up + 1:])
    # started from the estimate, released where it says: the twin's hand let go at release_after_s; the estimate
    # lags it (the estimator's own lag at the release, and the 0.3 deg the rule waits for)
    assert abs(math.degrees(ses.phi0) - math.degrees(gait.rock)) < 1.0
    released = float(run.config["release_after_s"])
    assert released <= ses.t_hand <= seen, (ses.t_hand, released)
    # and follows the object: its rocking angle against the run's truth, over the walk, a small part of the swing
    phi = np.array([r["shadow_phi"] for r in out])
    walk = np.array([p == "walk" for p in s["phase"]])
    err = math.degrees(float(np.sqrt(np.mean((phi - s["true_phi"])[walk] ** 2))))
    swing = math.degrees(float(np.sqrt(np.mean(s["true_phi"][walk] ** 2))))
    assert swing > 5.0 and err < 0.2 * swing, (err, swing)
    # its estimator on its simulated IMU reads what the run's estimator read
    d = np.array([r["shadow_est_phi"] for r in out]) - s["est_phi"]
    d = d[walk & np.isfinite(d)]
    assert math.degrees(float(np.sqrt(np.mean(d ** 2)))) < 0.25 * swing
    # the release placed within 0.15 s of the true one: the estimate leaves the held angle by the rule's 0.3 deg
    # only after the object has fallen that far (0.09 s at 14 deg, from the model's rest acceleration: taken off)
    # and after the estimator's own lag (0.168 s in all before the extrapolation back, 0.081 s after it)
    assert ses.t_hand - released < 0.15, (ses.t_hand, released)


@pytest.mark.parametrize("rock_deg", [8.0, 14.0, 20.0])
def test_release_from_estimate_extrapolates_back_to_the_release(rock_deg):
    """Rows of a hand start: held at phi0, released from rest at t_r, then the object's own free fall from the
    reduced model (integrated, not the rule's quadratic); with the model's rest acceleration the release is placed
    within a row of t_r, without it where the estimate left the 0.3 deg band (sqrt(2 tol / a) later)."""
    from scipy.integrate import solve_ivp

    from twin.estimation.reduced import ReducedTable
    from twin.experiments.replay import release_from_estimate, rest_accel
    from twin.model.dynamics import RockingModel
    from twin.model.gait import load_gait
    from twin.model.geometry import load_preset

    gait = load_gait("default").with_(rock=math.radians(rock_deg))
    table = ReducedTable(RockingModel(load_preset("cad_1p04kg"), gait.ab, gait.hee), gait.hee, damping=0.0)
    phi0, t_r, dt = gait.rock, 2.0, 0.008
    fall = solve_ivp(lambda t, y: [y[1], table.accel_scalar(y[0], y[1])], (t_r, t_r + 0.6), [phi0, 0.0],
                     dense_output=True, rtol=1e-10, atol=1e-12)
    t = np.arange(0.0, t_r + 0.6, dt)
    phi = np.where(t <= t_r, phi0, fall.sol(np.maximum(t, t_r))[0])
    phase = ["hold" if x < t_r + 0.3 else "walk" for x in t]  # the controller sees the release later
    t_seen = t_r + 0.3
    tol = math.radians(0.3)
    plain, p0 = release_from_estimate(t, phi, phase, t_seen, tol)
    back, _ = release_from_estimate(t, phi, phase, t_seen, tol, accel=rest_accel(gait))
    assert p0 == pytest.approx(phi0, abs=1e-12)
    a = abs(table.accel_scalar(phi0, 0.0))
    assert plain - t_r == pytest.approx(math.sqrt(2 * tol / a), abs=dt)  # where the band was left
    assert abs(back - t_r) <= dt  # the release itself, to a row
    # a hold with no estimate, and a band never left: the event's time and the last row's
    assert release_from_estimate(t, np.full_like(t, np.nan), phase, t_seen, tol) == (t_seen, None)
