"""Behaviour cloning of the PID cascade from flight logs, with DAgger-style relabelling.

The PID cascade is a function of the logged state, so every logged step — flown by PID, by a policy, or
with a policy in shadow — can be labelled with what the PID would have commanded there
(:func:`relabel`): the span's PID loops (:mod:`flightstack.control`, built from the log's own
parameters) are re-run over the flight in order, at the rates the autopilot runs them (position and
velocity at the 50 Hz navigation ticks, attitude and rate every step), so their integrators and filters
carry the same state they would have had. On a PID-flown log this reproduces the logged commands to
rounding (tests/test_bc.py); on a policy-flown log it gives DAgger's expert labels for the states the
policy visited. The fly-and-collect half of DAgger lives in ``sitl/dagger.py`` (it drives the simulator,
which ``flightstack`` never imports).

Observations come from the runtime's own builders (:data:`flightstack.policy.observations.BUILDERS`), fed
a :class:`VehicleState` from the ``est_*`` columns and the setpoint entering the span's first slot,
reconstructed from the ``sp_*`` columns (:func:`span_inputs`), so training and flight share one code path.

Labels are the PID's command at the policy's output level: ``rate_setpoint`` (``position..rate``) body
rates + collective thrust, ``torque_thrust`` (``attitude..rate``) torques + thrust, ``motors``
(``position..mixer``) the four rotor commands. (Spans starting at ``velocity`` or ``rate`` are not
reconstructed yet.)

``train_bc(config, out_dir, seed)`` (``method = "bc"`` configs of ``flightstack train``) writes
``out_dir/policy.pt`` and ``out_dir/learning_curve.png``. Config keys (TOML), all optional except a data
source:

============== ============================== =====================================================
key            default                        meaning
============== ============================== =====================================================
``logs``       ``[]``                         flight-log folders or glob patterns (relative to the
                                              current directory)
``dataset``    ``[]``                         Parquet datasets (``flightstack dataset``), a path or a list
``span``       ``"position..rate"``           ``position..rate`` (→ ``rate_setpoint``),
                                              ``attitude..rate`` (→ ``torque_thrust``) or
                                              ``position..mixer`` (→ ``motors``)
``name``       span with ``_`` for ``..``     the card's name
``hidden``     ``[64, 64]``                   hidden layer sizes
``activation`` ``"tanh"``                     hidden activation
``epochs``     ``40``                         passes over the training rows
``batch_size`` ``512``                        minibatch rows
``lr``         ``1e-3``                       Adam learning rate (cosine-annealed to 5 % over the epochs)
``relabel``    ``true``                       labels from :func:`relabel` (every step the cascade
                                              ran, whoever flew it); ``false``: the logged PID commands
                                              on PID-flown steps only
``stride``     ``4``                          keep every n-th step (4: the policy's 100 Hz)
``val_fraction`` ``0.15``                     the time tail of each flight held out for validation
``rate_hz``    ``100``                        the policy's rate
``warm_start`` none                           a policy file whose weights start the fit (DAgger rounds)
``threads``    ``1``                          torch threads
``bounded``    ``true``                       tanh output scaled to the authority the safety monitor
                                              allows (:func:`authority`); ``false``: linear output
``augment``    ``0``                          perturbed copies per navigation tick (``position..rate``):
                                              attitude turned up to ``augment_angle_deg`` (30), rate
                                              offset up to ``augment_rate_radps`` (1), velocity and
                                              position by ``augment_vel_mps`` (0.5) / ``augment_pos_m``
                                              (0.3) 1σ, labelled by the PID (:func:`perturbed_demos`)
============== ============================== =====================================================

The network never sees its previous-action inputs (their first-layer weights are held at zero): in PID
demonstrations the previous action is the PID's command a step earlier, nearly its command now, a
shortcut ("copycat") that does not hold in flight.
"""

from __future__ import annotations

import glob
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from flightstack.autopilot import NAV_RATE_HZ
from flightstack.copter.copter import CLIMB_INTENT_M
from flightstack.copter.control.attitude import AttitudeP
from flightstack.copter.control.hover_thrust import HoverThrustEstimator
from flightstack.copter.control.mixer import QuadMixer
from flightstack.copter.control.position import PositionP
from flightstack.copter.control.rate import RatePid
from flightstack.copter.control.setpoints import AttitudeSetpoint, PositionSetpoint, RateSetpoint
from flightstack.copter.control.velocity import VelocityPid
from flightstack.frames import quat_to_dcm
from flightstack.logs.flight_log import read_flight_log
from flightstack.learning.supervised_fit import fit_supervised
from flightstack.params import ParamStore, default_store
from flightstack.policy.mlp import Mlp
from flightstack.policy.observations import BUILDERS, DEFAULT_BUILDER, heading_matrix
from flightstack.policy.policy_file import make_card, save_policy
from flightstack.policy.span import Span, parse_span_name
from flightstack.vehicle_state import VehicleState

NAV_PERIOD_US = round(1e6 / NAV_RATE_HZ)
POLICY_FILE = "policy.pt"
_EST_POS = ("est_pos_n_m", "est_pos_e_m", "est_pos_d_m")
_EST_VEL = ("est_vel_n_mps", "est_vel_e_mps", "est_vel_d_mps")
_EST_Q = ("est_qx", "est_qy", "est_qz", "est_qw")
_EST_RATE = ("est_rate_x_radps", "est_rate_y_radps", "est_rate_z_radps")
_SP_POS = ("sp_pos_n_m", "sp_pos_e_m", "sp_pos_d_m")
_SP_VEL = ("sp_vel_n_mps", "sp_vel_e_mps", "sp_vel_d_mps")
_SP_ATT = ("sp_att_qx", "sp_att_qy", "sp_att_qz", "sp_att_qw")
#: logged PID command per output level (what :func:`relabel` must reproduce on a PID-flown log)
COMMAND_COLUMNS = {
    "rate_setpoint": ("sp_rate_x_radps", "sp_rate_y_radps", "sp_rate_z_radps", "sp_thrust"),
    "torque_thrust": ("out_torque_x_nm", "out_torque_y_nm", "out_torque_z_nm", "sp_thrust"),
    "motors": ("motor_0", "motor_1", "motor_2", "motor_3"),
}


@dataclass(frozen=True)
class Flight:
    """One flight's step columns (float64, time-ordered), the parameters it flew with, and the card of
    the policy loaded at start (None without one)."""
    columns: Mapping[str, np.ndarray]
    params: dict
    source: str
    policy_card: dict | None = None

    def column(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.columns["t_s"])


def flight_from_log(folder: str | Path) -> Flight:
    log = read_flight_log(folder)
    cols = {n: log.column(n) for n in log.table.column_names}          # float64, as the loops compute
    return Flight(cols, dict(log.run.get("params", {})), str(folder), (log.run.get("policy") or {}).get("card"))


def flights_from_dataset(path: str | Path) -> list[Flight]:
    from flightstack.learning.dataset import load_dataset
    data = load_dataset(path)
    names = [n for n in data.table.column_names if n != "flight"]
    flights = []
    for meta, rows in zip(data.flights, data.flight_slices()):
        cols = {n: data.column(n)[rows] for n in names}
        run = meta.get("run", {})
        flights.append(Flight(cols, dict(run.get("params", {})), f"{path}:{meta.get('source')}",
                              (run.get("policy") or {}).get("card")))
    return flights


def param_store(params: Mapping[str, float]) -> ParamStore:
    """The default parameter table with a log's values set (unknown names are ignored)."""
    store = default_store()
    for name, value in params.items():
        if name in store:
            store.set(name, value, persist=False)
    return store


def output_of(first: str, last: str) -> str:
    """The natural output level of a span: rate setpoint above the attitude loop, torques at and below it."""
    if last == "mixer":
        return "motors"
    return "rate_setpoint" if first in ("position", "velocity") else "torque_thrust"


def span_from_name(text: str) -> Span:
    first, last = parse_span_name(text)
    return Span(first, last, output_of(first, last))


# ------------------------------------------------------------------------------------- reconstruction
def _stack(flight: Flight, names: Sequence[str]) -> np.ndarray:
    return np.column_stack([flight.column(n) for n in names])


def vehicle_states(flight: Flight) -> list[VehicleState]:
    """The estimator's state at every step, as the controllers saw it."""
    t_us = np.rint(flight.column("t_s") * 1e6).astype(np.int64)
    pos, vel, quat, rate = (_stack(flight, c) for c in (_EST_POS, _EST_VEL, _EST_Q, _EST_RATE))
    return [VehicleState(int(t_us[i]), pos[i], vel[i], quat[i], rate[i]) for i in range(len(t_us))]


def nav_ticks(t_s: np.ndarray) -> np.ndarray:
    """Boolean mask of the steps on which the autopilot ran its navigation (50 Hz) part, and the dt it used."""
    t_us = np.rint(t_s * 1e6).astype(np.int64)
    tick = np.zeros(len(t_us), bool)
    dt_s = np.zeros(len(t_us))
    last = None
    for i, t in enumerate(t_us.tolist()):
        if last is None or t - last >= NAV_PERIOD_US - 1:
            tick[i], dt_s[i] = True, (NAV_PERIOD_US * 1e-6 if last is None else (t - last) * 1e-6)
            last = t
    return np.column_stack((tick, dt_s))


def _setpoint_yaw(flight: Flight, quat_est: np.ndarray) -> np.ndarray:
    """The task setpoint's yaw per step: the heading of the attitude setpoint (built at that yaw by
    :func:`~flightstack.copter.control.thrust_vector.attitude_from_accel`), or where a position-span policy flew
    (attitude setpoint not computed) from its logged observation's heading-frame attitude."""
    att = _stack(flight, _SP_ATT)
    yaw = np.full(len(att), np.nan)
    ok = np.isfinite(att).all(axis=1)
    for i in np.flatnonzero(ok):
        r = quat_to_dcm(att[i])
        yaw[i] = math.atan2(r[1, 0], r[0, 0])
    card = flight.policy_card
    if card is not None and card["observation"]["builder"] == "position_v1" and "nn_obs_0" in flight.columns:
        obs = _stack(flight, [f"nn_obs_{k}" for k in range(9)])
        use = ~ok & np.isfinite(obs).all(axis=1)
        for i in np.flatnonzero(use):
            heading = quat_to_dcm(quat_est[i]) @ obs[i].reshape(3, 3).T  # NED←heading = (NED←body)(body←heading)
            yaw[i] = math.atan2(heading[1, 0], heading[0, 0])
    return yaw


def span_inputs(flight: Flight, first: str) -> list:
    """The setpoint that entered slot ``first`` at every step (None where there was none): for
    ``attitude`` the logged attitude setpoint; for ``position`` the flight task's position setpoint,
    reconstructed from the log at each navigation tick (held in between, as the autopilot holds it):

    * position: ``sp_pos_*``; yaw: :func:`_setpoint_yaw`;
    * velocity feed-forward, per axis: the position loop inverted (``sp_vel = K·err + v_ff``) where its
      output is inside the speed limits, else the line trajectory's own step ``Δsp_pos / Δt`` (its
      carrot moves by exactly ``v·Δt`` a tick); where a position-span policy flew (no ``sp_vel``), the
      logged observation's velocity error;
    * acceleration feed-forward: the trajectory's change of speed along its direction between ticks
      (:class:`~flightstack.copter.navigation.line_trajectory.LineTrajectory`: a new leg starts from the speed
      carried along it; a carrot that brakes to rest short of its goal decelerates, one that reaches its
      goal stops with zero acceleration)."""
    n = len(flight)
    if first == "attitude":
        att, thrust = _stack(flight, _SP_ATT), flight.column("sp_thrust")
        return [AttitudeSetpoint(att[i], float(thrust[i])) if np.isfinite(att[i]).all() and np.isfinite(thrust[i])
                else None for i in range(n)]
    if first != "position":
        raise ValueError(f"span inputs for slot {first!r} are not reconstructed (position or attitude)")
    p = param_store(flight.params)
    gain = np.array([p["PSC_POSXY_P"], p["PSC_POSXY_P"], p["PSC_POSZ_P"]])
    speed_xy_max, up_max, down_max = p["PSC_VELXY_MAX"], p["PILOT_SPEED_UP"], p["PILOT_SPEED_DN"]
    pos_sp, vel_sp = _stack(flight, _SP_POS), _stack(flight, _SP_VEL)
    est_pos, est_vel, quat = _stack(flight, _EST_POS), _stack(flight, _EST_VEL), _stack(flight, _EST_Q)
    yaw = _setpoint_yaw(flight, quat)
    card = flight.policy_card
    has_obs = card is not None and card["observation"]["builder"] == "position_v1" and "nn_obs_14" in flight.columns
    obs_vel = _stack(flight, [f"nn_obs_{k}" for k in (12, 13, 14)]) if has_obs else None
    ticks = nav_ticks(flight.column("t_s"))
    out: list = [None] * n
    current, prev_pos, prev_vff = None, np.full(3, np.nan), np.zeros(3)
    for i in range(n):
        if not ticks[i, 0]:
            out[i] = current
            continue
        current, pos, dt = None, pos_sp[i], ticks[i, 1]
        if np.isfinite(pos).any() and math.isfinite(yaw[i]):
            err = pos - est_pos[i]
            vff = vel_sp[i] - np.where(np.isnan(err), 0.0, gain * err)
            step = (pos - prev_pos) / dt
            if math.hypot(vel_sp[i, 0], vel_sp[i, 1]) >= speed_xy_max * (1 - 1e-9) and np.isfinite(step[:2]).all():
                vff[:2] = step[:2]
            if vel_sp[i, 2] in (-up_max, down_max) and math.isfinite(step[2]):
                vff[2] = step[2]
            if not np.isfinite(vff).all() and obs_vel is not None and np.isfinite(obs_vel[i]).all():
                vff = heading_matrix(yaw[i]) @ obs_vel[i] + est_vel[i]
            if np.isfinite(vff).all():
                accel = _line_accel(vff, prev_vff, pos, prev_pos, dt)
                current = PositionSetpoint(pos.copy(), float(yaw[i]), vff, accel)
        prev_pos = pos
        prev_vff = current.vel_ff_ned_mps if current is not None else np.zeros(3)
        out[i] = current
    return out


def _line_accel(vff: np.ndarray, prev_vff: np.ndarray, pos: np.ndarray, prev_pos: np.ndarray,
                dt_s: float) -> np.ndarray:
    """The acceleration a line-trajectory carrot reports, from its velocity now and a tick ago."""
    if not np.isfinite(pos).all():
        return np.zeros(3)                                 # NaN axes (LAND, velocity targets): no ramp
    speed = float(np.linalg.norm(vff))
    if speed > 0:
        direction = vff / speed
        return direction * (speed - max(0.0, float(prev_vff @ direction))) / dt_s
    if np.array_equal(pos, prev_pos):
        return -prev_vff / dt_s                            # braked to rest short of the goal
    return np.zeros(3)                                     # reached the goal (or a new hold)


def relabel(flight: Flight, span: Span, states: list | None = None, inputs: list | None = None) -> np.ndarray:
    """What the PID would have commanded at the span's output level at every step, ``[N, 4]``; NaN where
    the cascade did not run its inner loops (disarmed, on the ground) or the span had no input.

    The span's loops are built from the flight's parameters and run in order over the whole flight, as
    the autopilot runs them: position → velocity on navigation ticks (with the logged hover-thrust
    estimate), attitude → rate every step, the mixer for ``motors``; all loops reset on the ground, as
    the autopilot resets them."""
    return _replay(flight, span, states, inputs)[0]


@dataclass(frozen=True)
class NavTick:
    """The velocity loop's state just before a navigation tick, and that tick's figures: enough to run
    the PID's tick again on another state (:func:`perturbed_demos`)."""
    integral: list
    d_filtered: list
    last_meas: list | None
    dt_s: float
    hover_thrust: float


def _replay(flight: Flight, span: Span, states: list | None = None,
            inputs: list | None = None) -> tuple[np.ndarray, list, dict]:
    """:func:`relabel`'s labels, the attitude setpoint the attitude loop was fed at each step and, for
    a position span, the :class:`NavTick` of each navigation tick (by step index)."""
    p = param_store(flight.params)
    states = states if states is not None else vehicle_states(flight)
    inputs = inputs if inputs is not None else span_inputs(flight, span.first)
    hover = HoverThrustEstimator(p["MOT_THST_HOVER"], learn=False)
    position, velocity, attitude, rate = PositionP(p), VelocityPid(p, hover), AttitudeP(p), RatePid(p)
    mixer = QuadMixer(p)
    armed, landed = flight.column("armed") == 1, flight.column("landed") == 1
    hover_thrust = flight.column("hover_thrust")
    ticks = nav_ticks(flight.column("t_s"))
    t_us = np.rint(flight.column("t_s") * 1e6).astype(np.int64)
    labels = np.full((len(states), 4), np.nan)
    fed: list = [None] * len(states)
    nav: dict[int, NavTick] = {}
    att_sp: AttitudeSetpoint | None = None
    sp_pos_d, sp_vel_d = flight.column("sp_pos_d_m"), flight.column("sp_vel_d_mps")
    sp_thrust = flight.column("sp_thrust")
    climb_wanted = False
    for i, state in enumerate(states):
        sp = inputs[i]
        if ticks[i, 0]:
            climb_mps = sp_vel_d[i]
            if span.first == "position":
                att_sp = None
                if sp is not None:
                    hover.value = float(hover_thrust[i])
                    pid = velocity.pid
                    nav[i] = NavTick(list(pid.integral), list(pid.d_filtered),
                                     None if pid._last_meas is None else list(pid._last_meas), ticks[i, 1], hover.value)
                    vel_sp = position.update(sp, state, ticks[i, 1])
                    att_sp = velocity.update(vel_sp, state, ticks[i, 1])
                    climb_mps = vel_sp.vel_ned_mps[2]
            else:
                att_sp = sp
            # the autopilot's climb intent (its _nav_loops): it decides whether the loops run on the ground
            if math.isnan(sp_pos_d[i]) and math.isnan(climb_mps):
                climb = sp_thrust[i] > 0.05
            else:
                climb = sp_pos_d[i] < state.pos_ned_m[2] - CLIMB_INTENT_M or climb_mps < -0.1
            climb_wanted = bool(climb) and bool(armed[i])
            if landed[i] and not climb_wanted:
                for loop in (position, velocity, attitude, rate):
                    loop.reset(state)
        if span.first == "attitude":
            att_sp = sp
        if not armed[i] or (landed[i] and not climb_wanted) or att_sp is None:
            continue
        dt_s = (t_us[i] - t_us[i - 1]) * 1e-6 if i else 0.0
        fed[i] = att_sp
        rate_sp: RateSetpoint = attitude.update(att_sp, state, dt_s)
        if span.output == "rate_setpoint":
            labels[i, :3], labels[i, 3] = rate_sp.rate_frd_radps, rate_sp.thrust
            continue
        out = rate.update(rate_sp, state, dt_s)
        if span.output == "torque_thrust":
            labels[i, :3], labels[i, 3] = out.torque_frd_nm, out.thrust
        else:
            labels[i] = mixer.mix(out.thrust, out.torque_frd_nm, in_flight=not landed[i])
    return labels, fed, nav


# ------------------------------------------------------------------------------------- demonstrations
@dataclass(frozen=True)
class Demonstrations:
    obs: np.ndarray                      # [N, obs size] raw observations (the builder's)
    actions: np.ndarray                  # [N, 4] the PID's command at the output level
    flight: np.ndarray                   # [N] index of the flight each row came from
    time_frac: np.ndarray                # [N] position of the row within its flight's kept rows, 0 … 1
    policy_flown: np.ndarray             # [N] True where a policy flew the step
    hover_thrust: np.ndarray             # [N] the autopilot's hover-thrust estimate there
    params: dict                         # the (first) flight's parameters

    @staticmethod
    def concat(parts: Sequence["Demonstrations"]) -> "Demonstrations":
        fields = ("obs", "actions", "flight", "time_frac", "policy_flown", "hover_thrust")
        return Demonstrations(*(np.concatenate([getattr(d, f) for d in parts]) for f in fields), parts[0].params)


def perturbed_demos(flight: Flight, ticks: np.ndarray, states: list, inputs: list, nav: dict,
                    copies: int, max_angle_rad: float, max_rate_radps: float, vel_sigma_mps: float,
                    pos_sigma_m: float, rng: np.random.Generator, builder) -> tuple[np.ndarray, np.ndarray]:
    """Extra pairs for a ``position..rate`` span, at navigation ticks: the logged state with its
    attitude turned by a random rotation of up to ``max_angle_rad``, its body rate offset by up to
    ``max_rate_radps`` per axis, its velocity and position offset by Gaussians of ``vel_sigma_mps`` /
    ``pos_sigma_m``, labelled by running the PID's tick on it from the velocity loop's logged-flight
    state (:class:`NavTick`; its derivative memory moved by the same velocity offset, as if the offset
    had persisted) — the PID's exact command there. These are the states a policy that errs reaches;
    in the PID's own flights the vehicle hugs the PID's setpoints, too closely for a fit to learn the
    loops' gains from them alone (the velocity integrator it cannot see explains the rest)."""
    p = param_store(flight.params)
    hover = HoverThrustEstimator(p["MOT_THST_HOVER"], learn=False)
    position, velocity, attitude = PositionP(p), VelocityPid(p, hover), AttitudeP(p)
    obs, labels = [], []
    for i in np.repeat(ticks, copies):
        s, tick = states[i], nav[i]
        axis = rng.standard_normal(3)
        turn = Rotation.from_rotvec(axis / np.linalg.norm(axis) * max_angle_rad * rng.uniform() ** 0.5)
        quat = (Rotation.from_quat(s.quat) * turn).as_quat()            # body-frame turn, scalar-last
        dv = rng.normal(0.0, vel_sigma_mps, 3)
        moved = VehicleState(s.t_us, s.pos_ned_m + rng.normal(0.0, pos_sigma_m, 3), s.vel_ned_mps + dv, quat,
                             s.rate_frd_radps + rng.uniform(-max_rate_radps, max_rate_radps, 3))
        pid = velocity.pid
        pid.integral, pid.d_filtered = list(tick.integral), list(tick.d_filtered)
        pid._last_meas = None if tick.last_meas is None else (np.array(tick.last_meas) + dv).tolist()
        hover.value = tick.hover_thrust
        att_sp = velocity.update(position.update(inputs[i], moved, tick.dt_s), moved, tick.dt_s)
        rate_sp = attitude.update(att_sp, moved, 0.0)
        label = np.append(rate_sp.rate_frd_radps, rate_sp.thrust)
        obs.append(builder.build(moved, inputs[i], label))
        labels.append(label)
    return np.array(obs).reshape(-1, builder.size(4)), np.array(labels).reshape(-1, 4)


def demonstrations(flights: Sequence[Flight], span: Span, relabelled: bool = True, stride: int = 4,
                   builder: str | None = None, augment: int = 0, augment_angle_deg: float = 30.0,
                   augment_rate_radps: float = 1.0, augment_vel_mps: float = 0.5, augment_pos_m: float = 0.3,
                   seed: int = 0, val_fraction: float = 0.15) -> Demonstrations:
    """Observation / PID-command pairs of the steps of ``flights`` on which the cascade ran (armed, in the
    air or taking off; every ``stride``-th). The previous action is the command of the step before (as in
    shadow)."""
    b = BUILDERS[builder or DEFAULT_BUILDER[span.first]]
    parts = []
    for k, flight in enumerate(flights):
        states = vehicle_states(flight)
        inputs = span_inputs(flight, span.first)
        if relabelled:
            labels, fed, nav = _replay(flight, span, states, inputs)
        else:
            labels = _stack(flight, COMMAND_COLUMNS[span.output])
        flown = flight.column("controller") == 1 if "controller" in flight.columns else np.zeros(len(flight), bool)
        keep = np.isfinite(labels).all(axis=1) & np.array([s is not None for s in inputs])
        if not relabelled:
            keep &= ~flown & (flight.column("armed") == 1) & (flight.column("landed") == 0)
        rows = np.flatnonzero(keep)[::stride]
        if not len(rows):
            continue
        prev = np.vstack((np.zeros((1, 4)), labels[:-1]))
        prev = np.where(np.isfinite(prev), prev, 0.0)
        obs = np.array([b.build(states[i], inputs[i], prev[i]) for i in rows])
        hover = flight.column("hover_thrust")
        parts.append((obs, labels[rows], np.full(len(rows), k), np.linspace(0.0, 1.0, len(rows)), flown[rows],
                      hover[rows]))
        if augment and relabelled:
            if span.first != "position" or span.output != "rate_setpoint":
                raise ValueError("augmentation is implemented for position..rate spans only")
            cut = np.flatnonzero(keep)[round((1.0 - val_fraction) * keep.sum()) - 1]   # never the validation tail
            ticks = np.array([i for i in nav if i <= cut and keep[i]], dtype=int)
            rng = np.random.default_rng([seed, k])
            x, y = perturbed_demos(flight, ticks, states, inputs, nav, augment, math.radians(augment_angle_deg),
                                   augment_rate_radps, augment_vel_mps, augment_pos_m, rng, b)
            parts.append((x, y, np.full(len(y), k), np.zeros(len(y)), np.zeros(len(y), bool),
                          np.repeat(hover[ticks], augment)))
    if not parts:
        raise ValueError("no steps with a span input and a running cascade in the flights given")
    return Demonstrations(*(np.concatenate(c) for c in zip(*parts)), dict(flights[0].params))


# ------------------------------------------------------------------------------------- training
@dataclass(frozen=True)
class FitResult:
    path: Path
    train_loss: float                    # normalised MSE (1.0: predicting the mean)
    val_loss: float
    initial_val_loss: float
    samples: int
    seconds: float
    curve: list[tuple[float, float]]     # (train, val) per epoch


def load_flights(config: Mapping) -> list[Flight]:
    """The flights a config names under ``logs`` (folders or glob patterns) and ``dataset``."""
    flights = []
    logs = config.get("logs", [])
    for pattern in [logs] if isinstance(logs, str) else logs:
        matches = sorted(glob.glob(str(pattern))) or [str(pattern)]
        flights += [flight_from_log(m) for m in matches]
    datasets = config.get("dataset", [])
    for path in [datasets] if isinstance(datasets, str) else datasets:
        flights += flights_from_dataset(path)
    if not flights:
        raise ValueError("a bc config needs 'logs' (flight-log folders) or 'dataset' (Parquet files)")
    return flights


def freeze_inputs(net: Mlp, n_used: int) -> None:
    """Hold the first-layer weights of ``net``'s inputs from ``n_used`` on (the previous action) at zero:
    zeroed now, and their gradient masked by a hook, so training never moves them."""
    first = net.layers[0].weight
    keep = torch.zeros_like(first)
    keep[:, :n_used] = 1.0
    with torch.no_grad():
        first.mul_(keep)
    first.register_hook(lambda grad: grad * keep)


def authority(span: Span, demos: Demonstrations) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of each action component: what the safety monitor allows
    (:func:`flightstack.policy.safety_monitor.action_limits`) with the flights' parameters at their
    lowest hover-thrust estimate (the thrust ceiling scales with it)."""
    from flightstack.policy.safety_monitor import action_limits
    limits = action_limits(param_store(demos.params), span, float(np.min(demos.hover_thrust)))
    return np.array(limits.low, float), np.array(limits.high, float)


def augmentation(config: Mapping) -> dict:
    """The :func:`demonstrations` augmentation arguments a config sets."""
    return {"augment": int(config.get("augment", 0)),
            "augment_angle_deg": float(config.get("augment_angle_deg", 30.0)),
            "augment_rate_radps": float(config.get("augment_rate_radps", 1.0)),
            "augment_vel_mps": float(config.get("augment_vel_mps", 0.5)),
            "augment_pos_m": float(config.get("augment_pos_m", 0.3))}


def _normalisation(x: np.ndarray, n_features: int) -> tuple[np.ndarray, np.ndarray]:
    mean, std = x.mean(axis=0), x.std(axis=0)
    std = np.where(std > 1e-9, std, 1.0)            # constant inputs pass unscaled
    mean[n_features:], std[n_features:] = 0.0, 1.0  # previous action: unused, see the module docstring
    return mean, std


def train_bc(config: dict, out_dir: Path, seed: int) -> Path:
    """Fit a policy to the PID's commands on the flights the config names; writes ``out_dir/policy.pt``
    (and ``learning_curve.png``) and returns the policy file's path."""
    return fit_bc(config, out_dir, seed).path


def fit_bc(config: dict, out_dir: Path, seed: int, flights: Sequence[Flight] | None = None,
           demos: Demonstrations | None = None, progress: bool = True) -> FitResult:
    """:func:`train_bc` with its losses; ``flights`` (or their ready ``demos``) given in Python replace
    the config's data sources."""
    start_s = time.perf_counter()
    torch.set_num_threads(int(config.get("threads", 1)))   # a small MLP: more threads only contend
    span = span_from_name(config.get("span", "position..rate"))
    if demos is None:
        flights = list(flights) if flights is not None else load_flights(config)
        demos = demonstrations(flights, span, bool(config.get("relabel", True)), int(config.get("stride", 4)),
                               **augmentation(config), seed=seed, val_fraction=float(config.get("val_fraction", 0.15)))
    sources = [f.source for f in flights] if flights is not None else config.get("logs", [])
    builder = BUILDERS[DEFAULT_BUILDER[span.first]]
    n_features = len(builder.feature_names)
    val = demos.time_frac >= 1.0 - float(config.get("val_fraction", 0.15))
    train = ~val
    obs_mean, obs_std = _normalisation(demos.obs[train], n_features)
    label_mean, label_std = demos.actions[train].mean(axis=0), demos.actions[train].std(axis=0)
    label_std = np.where(label_std > 1e-9, label_std, 1.0)
    bounded = bool(config.get("bounded", True))
    if bounded:                          # tanh output spanning the authority the safety monitor allows
        low, high = authority(span, demos)
        act_offset, act_scale = (high + low) / 2, 0.99 * (high - low) / 2
    else:
        act_offset, act_scale = label_mean, label_std
    x = torch.tensor((demos.obs - obs_mean) / obs_std, dtype=torch.float32)
    y = torch.tensor((demos.actions - label_mean) / label_std, dtype=torch.float32)
    # the loss compares physical actions, each scaled by its label's spread: 1.0 is predicting the mean
    out_offset = torch.tensor((act_offset - label_mean) / label_std, dtype=torch.float32)
    out_scale = torch.tensor(act_scale / label_std, dtype=torch.float32)
    hidden = [int(h) for h in config.get("hidden", [64, 64])]
    activation = config.get("activation", "tanh")
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = Mlp(x.shape[1], 4, hidden, activation, output_activation="tanh" if bounded else "none")
    if config.get("warm_start"):
        from flightstack.policy.policy_file import load_policy
        net.load_state_dict(load_policy(config["warm_start"]).net.net.state_dict())
    freeze_inputs(net, n_features)

    def loss(out: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
        return torch.mean((out_offset + out_scale * out - label) ** 2)

    initial_val, curve = fit_supervised(net, loss, (x[train], y[train]), (x[val], y[val]), config, seed,
                                        batch_size=512, lr=1e-3, desc=f"bc {span}", progress=progress)
    train_loss, val_loss = curve[-1] if curve else (math.nan, initial_val)
    seconds = time.perf_counter() - start_s
    name = config.get("name", str(span).replace("..", "_"))
    provenance = {
        "trainer": "flightstack/learning/bc.py", "method": "behaviour cloning of the PID cascade"
        + (", DAgger relabelling" if config.get("relabel", True) else ""),
        "data": sources, "samples": int(train.sum()), "val_samples": int(val.sum()),
        "policy_flown_samples": int(demos.policy_flown.sum()),
        "config": json.loads(json.dumps(config, default=str)), "seed": int(seed),
        "wall_time_s": round(seconds, 2), "train_loss": train_loss, "val_loss": val_loss,
        "initial_val_loss": initial_val, "loss": "MSE of the command normalised to unit variance",
    }
    card = make_card(name, str(span), span.output, rate_hz=float(config.get("rate_hz", 100.0)),
                     obs_mean=obs_mean, obs_std=obs_std, scale=act_scale, offset=act_offset, hidden=hidden,
                     activation=activation, output_activation="tanh" if bounded else "none",
                     provenance=provenance)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / POLICY_FILE
    save_policy(path, card, net)
    if curve:
        _plot_curve(curve, out_dir / "learning_curve.png", str(span))
    return FitResult(path, train_loss, val_loss, initial_val, int(train.sum()), seconds, curve)


def _plot_curve(curve: list[tuple[float, float]], path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 3.5))
    epochs = np.arange(1, len(curve) + 1)
    ax.semilogy(epochs, [c[0] for c in curve], label="train")
    ax.semilogy(epochs, [c[1] for c in curve], label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("normalised MSE")
    ax.set_title(f"behaviour cloning, {title}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
