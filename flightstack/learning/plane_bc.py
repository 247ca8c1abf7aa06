"""Behaviour cloning of the fixed wing's PID attitude loop (span ``attitude..surfaces``) from plane flight
logs, with DAgger-style relabelling.

The PID attitude loop (:class:`~flightstack.plane.control.attitude.PlaneAttitudeControl`) is a function
of the logged state: :func:`relabel` re-runs it, built from the log's own parameters, over the flight in
order on the steps the autopilot ran it (100 Hz while armed outside MANUAL, the loops reset at arming),
so its integrators carry the state they had in flight. Its input is the estimate (``est_*`` columns, the
airspeed estimate and the lateral specific force the loop read, from the plane's trace) and the attitude
setpoint (``sp_roll_rad``, ``sp_pitch_rad``, ``sp_throttle``). On a PID-flown log this reproduces the
logged surfaces (tests/test_plane_policy.py); on a policy-flown log it gives DAgger's expert labels for the
states the policy visited (the PID runs beside the policy in flight too).

Samples are the airborne attitude steps (not landed, not on a ground roll: on a PID-flown step whose
logged rudder is not the loop's, the ground steering had the rudder); observations come from the
runtime's builder (``plane_attitude_v1``, :mod:`flightstack.policy.observations`), so training and flight
share one code path. The network's tanh output is the surfaces' ±1 throw itself, the limits of the PID
loop. As in :mod:`flightstack.learning.bc`, the previous-action inputs are held at zero weight.

``train_plane_bc(config, out_dir, seed)`` (``method = "plane_bc"`` configs of ``flightstack train``)
writes ``out_dir/policy.pt`` and ``out_dir/learning_curve.png``. Config keys: ``logs`` (flight-log
folders or glob patterns; required), ``name`` (``"plane_attitude"``), ``hidden`` (``[64, 64]``),
``activation`` (``"tanh"``), ``epochs`` (``40``), ``batch_size`` (``256``), ``lr`` (``2e-3``, cosine to
5 %), ``relabel`` (``true``; ``false``: the logged commands of PID-flown steps), ``val_fraction`` (``0.15``,
the time tail of each flight), ``warm_start`` (a policy file), ``threads`` (``1``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from flightstack.frames import GRAVITY_MPS2, quat_to_dcm
from flightstack.learning.bc import (_EST_POS, _EST_Q, _EST_RATE, _EST_VEL, POLICY_FILE, Flight, _normalisation,
                                     _plot_curve, freeze_inputs, load_flights, nav_ticks)
from flightstack.learning.supervised_fit import fit_supervised
from flightstack.params import default_store
from flightstack.plane.control.attitude import PlaneAttitudeControl, PlaneAttitudeGains
from flightstack.plane.control.error_integrals import ErrorIntegrals
from flightstack.plane.control.setpoints import PlaneAttitudeSetpoint
from flightstack.plane.modes import PlaneMode
from flightstack.plane.plane import ATTITUDE_RATE_HZ
from flightstack.plane.policy_span import PLANE_SPAN
from flightstack.policy.mlp import Mlp
from flightstack.policy.observations import BUILDERS, PLANE_BUILDER
from flightstack.policy.policy_file import load_policy, make_card, save_policy
from flightstack.vehicle_state import VehicleState

SURFACE_COLUMNS = ("out_aileron", "out_elevator", "out_rudder")
_PERIOD_US = 1e6 / ATTITUDE_RATE_HZ


@dataclass(frozen=True)
class PlaneDemos:
    obs: np.ndarray                      # [N, 17] raw observations
    actions: np.ndarray                  # [N, 3] the PID's surfaces
    logged: np.ndarray                   # [N, 3] the surfaces applied in flight
    flight: np.ndarray                   # [N] flight index
    time_frac: np.ndarray                # [N] position within the flight's samples, 0 … 1
    policy_flown: np.ndarray             # [N] True where a policy flew the step

    @staticmethod
    def concat(parts: Sequence["PlaneDemos"]) -> "PlaneDemos":
        return PlaneDemos(*(np.concatenate([getattr(d, f) for d in parts])
                            for f in ("obs", "actions", "logged", "flight", "time_frac", "policy_flown")))


def _cols(flight: Flight, names: Sequence[str]) -> np.ndarray:
    return np.column_stack([flight.column(n) for n in names])


def attitude_ticks(flight: Flight) -> tuple[np.ndarray, np.ndarray]:
    """Row indices on which the attitude loop ran, and the dt it was given (Plane._control's schedule:
    armed, the demand of the last navigation tick not MANUAL's, a period since the last run)."""
    t_us = np.rint(flight.column("t_s") * 1e6).astype(np.int64).tolist()
    nav = nav_ticks(flight.column("t_s"))[:, 0] > 0.5
    armed, mode = flight.column("armed") > 0.5, flight.column("mode").tolist()
    rows, dts, last, manual = [], [], None, True
    for i, t in enumerate(t_us):
        if nav[i]:
            manual = mode[i] == int(PlaneMode.MANUAL)
        if armed[i] and not manual and (last is None or t - last >= _PERIOD_US - 1):
            dts.append(1.0 / ATTITUDE_RATE_HZ if last is None else min((t - last) * 1e-6, 2.0 / ATTITUDE_RATE_HZ))
            rows.append(i)
            last = t
    return np.array(rows, int), np.array(dts)


def state_at(flight: Flight, i: int, cache: dict) -> VehicleState:
    """The estimate on row ``i`` as the attitude loop saw it."""
    if not cache:
        cache.update(pos=_cols(flight, _EST_POS), vel=_cols(flight, _EST_VEL), q=_cols(flight, _EST_Q),
                     rate=_cols(flight, _EST_RATE), f=flight.column("est_lat_force_mps2"),
                     t=np.rint(flight.column("t_s") * 1e6).astype(np.int64), v=flight.column("est_airspeed_mps"))
    q = cache["q"][i]
    # an acceleration whose body-y specific force is the logged one (the loop reads nothing else of it)
    accel = quat_to_dcm(q) @ np.array((0.0, float(cache["f"][i]), -GRAVITY_MPS2)) + np.array((0.0, 0.0, GRAVITY_MPS2))
    return VehicleState(int(cache["t"][i]), cache["pos"][i], cache["vel"][i], q, cache["rate"][i], accel, True,
                        float(cache["v"][i]))


def _gains(params: Mapping[str, float]) -> PlaneAttitudeGains:
    store = default_store(vehicle="plane")
    for name, value in params.items():
        if name in store:
            store.set(name, value, persist=False)
    return PlaneAttitudeGains.from_params(store)


def plane_demos(flight: Flight, index: int = 0, relabelled: bool = True) -> PlaneDemos:
    """The airborne attitude steps of one flight: observations and PID labels (see the module docstring)."""
    rows, dts = attitude_ticks(flight)
    pid = PlaneAttitudeControl(_gains(flight.params))
    integrals = ErrorIntegrals(pid.gains.SCALING_SPEED)
    builder = BUILDERS[PLANE_BUILDER]
    armed, landed = flight.column("armed"), flight.column("landed")
    sp = _cols(flight, ("sp_roll_rad", "sp_pitch_rad", "sp_throttle"))
    out = _cols(flight, SURFACE_COLUMNS)
    neural = flight.column("controller") == 1 if "controller" in flight.columns else np.zeros(len(flight), bool)
    cache: dict = {}
    obs, act, logged, keep_rows = [], [], [], []
    for i, dt in zip(rows.tolist(), dts.tolist()):
        state = state_at(flight, i, cache)
        if i == 0 or armed[i - 1] < 0.5:
            pid.reset(state)                                # armed on this row: _on_arm reset the loops
            integrals.reset()
        setpoint = PlaneAttitudeSetpoint(float(sp[i, 0]), float(sp[i, 1]), float(sp[i, 2]))
        cmd = pid.update(setpoint, state, dt)
        inp = integrals.update(setpoint, state, dt)
        # on the ground roll the rudder steers (Plane._ground_steer): the steps where it is not the loop's
        steering = not neural[i] and abs(cmd.rudder - out[i, 2]) > 1e-6
        if landed[i] > 0.5 or steering or not np.isfinite(sp[i]).all():
            continue
        obs.append(builder.build(state, inp, out[i - 1] if i > 0 else np.zeros(3)))
        act.append((cmd.aileron, cmd.elevator, cmd.rudder) if relabelled else tuple(out[i]))
        logged.append(out[i])
        keep_rows.append(i)
    n = len(keep_rows)
    flown = neural[keep_rows] if n else np.zeros(0, bool)
    demos = PlaneDemos(np.array(obs).reshape(n, builder.size(3)), np.array(act).reshape(n, 3),
                       np.array(logged).reshape(n, 3), np.full(n, index), np.linspace(0.0, 1.0, n), flown)
    if not relabelled:                    # the logged command is the PID's only where the PID flew
        keep = ~demos.policy_flown
        demos = PlaneDemos(*(getattr(demos, f)[keep] for f in ("obs", "actions", "logged", "flight", "time_frac",
                                                                "policy_flown")))
    return demos


@dataclass(frozen=True)
class PlaneFit:
    path: Path
    train_loss: float
    val_loss: float
    initial_val_loss: float
    val_rms: tuple[float, float, float]       # RMS imitation error per surface on the validation rows
    samples: int
    seconds: float


def train_plane_bc(config: dict, out_dir: Path, seed: int) -> Path:
    """Fit a plane attitude policy to the PID on the logs the config names; returns the policy file."""
    return fit_plane_bc(config, out_dir, seed).path


def fit_plane_bc(config: dict, out_dir: Path, seed: int, flights: Sequence[Flight] | None = None,
                 progress: bool = True) -> PlaneFit:
    """:func:`train_plane_bc` with its figures; ``flights`` given in Python replace the config's logs."""
    start_s = time.perf_counter()
    torch.set_num_threads(int(config.get("threads", 1)))
    flights = list(flights) if flights is not None else load_flights(config)
    relabelled = bool(config.get("relabel", True))
    demos = PlaneDemos.concat([plane_demos(f, k, relabelled) for k, f in enumerate(flights)])
    if len(demos.obs) == 0:
        raise ValueError("the logs hold no airborne attitude steps")
    builder = BUILDERS[PLANE_BUILDER]
    n_features = len(builder.feature_names)
    val = demos.time_frac >= 1.0 - float(config.get("val_fraction", 0.15))
    train = ~val
    obs_mean, obs_std = _normalisation(demos.obs[train], n_features)
    label_std = np.maximum(demos.actions[train].std(axis=0), 1e-3)
    x = torch.tensor((demos.obs - obs_mean) / obs_std, dtype=torch.float32)
    y = torch.tensor(demos.actions, dtype=torch.float32)
    weight = torch.tensor(1.0 / label_std ** 2, dtype=torch.float32)     # each surface by its label's spread
    hidden = [int(h) for h in config.get("hidden", [64, 64])]
    activation = config.get("activation", "tanh")
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = Mlp(x.shape[1], 3, hidden, activation, output_activation="tanh")
    if config.get("warm_start"):
        net.load_state_dict(load_policy(config["warm_start"], vehicle="plane").net.net.state_dict())
    freeze_inputs(net, n_features)

    def loss(out: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
        return torch.mean((out - label) ** 2 * weight)

    xv, yv = x[val], y[val]
    initial_val, curve = fit_supervised(net, loss, (x[train], y[train]), (xv, yv), config, seed, batch_size=256,
                                        lr=2e-3, desc="bc attitude..surfaces", progress=progress)
    train_loss, val_loss = curve[-1] if curve else (math.nan, initial_val)
    with torch.no_grad():
        val_rms = tuple(float(v) for v in torch.sqrt(torch.mean((net(xv) - yv) ** 2, dim=0))) if len(xv) else (
            math.nan,) * 3
    seconds = time.perf_counter() - start_s
    provenance = {
        "trainer": "flightstack/learning/plane_bc.py", "method": "behaviour cloning of the plane's PID attitude "
        "loop" + (", DAgger relabelling" if relabelled else ""),
        "data": [f.source for f in flights], "samples": int(train.sum()), "val_samples": int(val.sum()),
        "policy_flown_samples": int(demos.policy_flown.sum()),
        "config": json.loads(json.dumps(config, default=str)), "seed": int(seed), "wall_time_s": round(seconds, 2),
        "train_loss": train_loss, "val_loss": val_loss, "initial_val_loss": initial_val,
        "val_rms_surfaces": list(val_rms), "loss": "MSE of the surfaces, each over its label's variance",
    }
    card = make_card(config.get("name", "plane_attitude"), PLANE_SPAN, "surfaces", vehicle="plane",
                     rate_hz=float(ATTITUDE_RATE_HZ), obs_mean=obs_mean, obs_std=obs_std, hidden=hidden,
                     activation=activation, output_activation="tanh", provenance=provenance)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / POLICY_FILE
    save_policy(path, card, net)
    if curve:
        _plot_curve(curve, out_dir / "learning_curve.png", PLANE_SPAN)
    return PlaneFit(path, train_loss, val_loss, initial_val, val_rms, int(train.sum()), seconds)
