"""N quadrotors stepped together in torch: the training simulator, built from a :class:`QuadModel`.

Physics per vehicle, the same as ``sitl/quad_mujoco.py`` (see its docstring and ``models/hummingbird``):
plus frame (rotor 0 front, 1 right, 2 back, 3 left; 0 and 2 spin CCW seen from above), each rotor's speed
follows its command through a first-order lag with spin-up and spin-down time constants (exact for a
command held over the step), thrust ``k_f ω²`` along body −z, reaction torque ``k_m k_f ω²`` opposite to
the spin, rotor drag ``−c_d Σω v⊥`` and rolling moment ``−c_rm Σω v⊥`` on the air-relative body velocity
perpendicular to the rotor axis (in yaw taken at the rotor hubs: ``−c_d l² Σω r``), fuselage drag
``−k_fus |v| v``, gravity, and Euler's equations for the diagonal inertia including the gyroscopic term
``ω × Iω``.

Integration is MuJoCo's ``Euler`` integrator (semi-implicit Euler, as the MJCF's ``<option>`` asks):
forces from the state at the start of the step, velocities advanced by ``dt`` times the accelerations,
then position by the new velocity and attitude by the exact rotation of the new body rate over ``dt``.

State is in NED / FRD like :class:`flightstack.vehicle_state.VehicleState`, float32, one row per vehicle;
the tensors are updated in place, so a reference to one stays current. No ground: a task ends vehicles
that reach it.

Speed: by hand, because torch's eager CPU ops cost microseconds each whatever their size, a step is a few
dozen whole-batch ops on component-major storage (``[k, N]``, each component one contiguous row), and the
rotation matrix and the quaternion product are each one matmul of a constant with an outer product
(:func:`_bilinear`). About 10 M vehicle-steps/s on one core at 4096 vehicles (``bench/bench_training.py``).
"""

from __future__ import annotations


import torch

from flightstack.learning.quad_model import QuadModel
from flightstack.learning.randomisation import Randomisation

_DTYPE = torch.float32


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """[N, 4] scalar-last FRD→NED quaternions → [N, 3, 3] rotation matrices ``v_ned = R v_frd``."""
    rows = rotation_rows(q.reshape(-1, 4).T)
    return rows.T.reshape(q.shape[:-1] + (3, 3))


def rotation_rows(q: torch.Tensor) -> torch.Tensor:
    """Component-major [4, M] quaternions → [9, M] rotation matrices, entry ``R[i, j]`` in row ``3 i + j``:
    one matmul of the quaternion's outer product with the quadratic form (the ``[N, 4]`` element-wise
    formula costs ~10× as much on CPU, where a 4- or 16-wide inner axis is slow to broadcast)."""
    q = q.contiguous()                          # a transposed [N, 4] view is ~30× slower to broadcast
    return _ROTATION_FORM[q.dtype] @ (q[:, None] * q[None]).reshape(16, -1)


def _rotation_polynomial(q: torch.Tensor) -> torch.Tensor:
    """[N, 4] → [N, 3, 3]: the rotation matrix as a homogeneous quadratic in ``q`` (the 1 on the diagonal
    written as ``|q|²``), element by element; what :data:`_ROTATION_FORM` is built from."""
    x, y, z, w = q.unbind(-1)
    return torch.stack((
        w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z,
    ), dim=-1).reshape(q.shape[:-1] + (3, 3))


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``a ⊗ b`` of scalar-last quaternions, batched."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack((aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx,
                        aw * bz + ax * by - ay * bx + az * bw,
                        aw * bw - ax * bx - ay * by - az * bz), dim=-1)


def _bilinear(f, size_a: int, size_b: int) -> torch.Tensor:
    """The matrix ``M`` with ``f(a, b) = M @ outer(a, b).flatten()`` for a bilinear ``f`` of batched
    vectors: column ``i * size_b + j`` is ``f(e_i, e_j)``. Turns a product into one matmul."""
    a = torch.eye(size_a, dtype=torch.float64).repeat_interleave(size_b, dim=0)
    b = torch.eye(size_b, dtype=torch.float64).repeat(size_a, 1)
    return f(a, b).reshape(size_a * size_b, -1).T.to(_DTYPE)


def _rotation_form(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The symmetric bilinear form of :func:`_rotation_polynomial`, by polarisation:
    ``B(a, b) = (Q(a + b) − Q(a − b)) / 4``."""
    return (_rotation_polynomial(a + b) - _rotation_polynomial(a - b)) / 4.0


_ROTATION_FORM = {dtype: _bilinear(_rotation_form, 4, 4).to(dtype) for dtype in (torch.float32, torch.float64)}


class BatchedQuad:
    """N Hummingbirds in torch (float32), state in NED/FRD like :mod:`flightstack.vehicle_state`.

    State tensors ``[N, k]``: ``pos_ned_m`` (3), ``vel_ned_mps`` (3), ``quat`` (4, scalar-last x, y, z, w,
    FRD→NED), ``rate_frd_radps`` (3), ``rotor_speed_radps`` (4), and ``specific_force_frd_mps2`` (3, of
    the step just taken, what an accelerometer reads). ``wind_ned_mps`` [N, 3] (zero unless a task writes
    into it) is the air's velocity. Per-vehicle figures after randomisation, redrawn at each reset:
    ``mass_kg`` [N], ``inertia_kgm2`` [N, 3], ``thrust_coeff`` [N], ``moment_coeff_m`` [N],
    ``motor_tau_up_s`` [N], ``motor_tau_down_s`` [N], ``rotor_drag_coeff`` [N], ``latency_steps`` [N]
    (int64). The ``[N, k]`` tensors are transposed views of component-major storage (``[k, N]``, one
    contiguous row per component, which is what makes a step a few dozen flat loops): index, slice and
    write into them freely; call ``.contiguous()`` before ``.view()``.

    The model's rolling moment and fuselage drag matter on the Hummingbird: without them 1 s open loop
    drifts 3° in hover and 24° after a throw from MuJoCo's attitude.
    """

    def __init__(self, model: QuadModel, num_envs: int, dt_s: float = 0.0025,
                 randomisation: Randomisation | None = None, seed: int = 0, device: str = "cpu"):
        if num_envs < 1 or dt_s <= 0:
            raise ValueError("BatchedQuad needs num_envs >= 1 and dt_s > 0")
        self.model = model
        self.num_envs = n = num_envs
        self.dt_s = dt_s
        self.randomisation = r = randomisation if randomisation is not None else Randomisation()
        self.device = dev = torch.device(device)
        self.generator = torch.Generator(dev).manual_seed(seed)
        self.arm_length_m = arm = model.arm_length_m
        self.max_rotor_speed_radps = model.max_rotor_speed_radps
        self.gravity_mps2 = model.gravity_mps2
        self.rolling_moment_coeff = model.rolling_moment_coeff
        self.fuselage_drag_kgpm = model.fuselage_drag_kgpm
        self._arm_sq_m2 = model.arm_length_m ** 2           # yaw damping: the rotor drag at the hubs

        def zeros(*shape: int, dtype: torch.dtype = _DTYPE) -> torch.Tensor:
            return torch.zeros(shape, dtype=dtype, device=dev)

        # Rows: position 0:3, velocity 3:6, quaternion 6:10, rate 10:13, rotor speed 13:17, specific force 17:20.
        self._x = x = zeros(20, n)
        self.pos_ned_m, self.vel_ned_mps, self.quat = x[0:3].T, x[3:6].T, x[6:10].T
        self.rate_frd_radps, self.rotor_speed_radps = x[10:13].T, x[13:17].T
        self.specific_force_frd_mps2 = x[17:20].T
        self._wind = zeros(3, n)
        self.wind_ned_mps = self._wind.T
        self.mass_kg = zeros(n)
        self._inertia = zeros(3, n)
        self.inertia_kgm2 = self._inertia.T
        self.thrust_coeff = zeros(n)
        self.moment_coeff_m = zeros(n)
        self.motor_tau_up_s = zeros(n)
        self.motor_tau_down_s = zeros(n)
        self.rotor_drag_coeff = zeros(n)
        self.latency_steps = zeros(n, dtype=torch.int64)
        # Step factors derived from the figures at reset.
        self._inv_mass = zeros(n)
        self._alpha_up = zeros(n)
        self._alpha_down = zeros(n)
        self._neg_drag = zeros(n)
        self._rate_gain = zeros(3, n)       # dt / I
        self._gyro_gain = zeros(3, n)       # −dt (I_z − I_y) / I_x, ... : ω × Iω for a diagonal I
        # Constant maps: rotor thrusts → (−ΣT, τx, τy, ΣT with spin sign), and the quadratic / bilinear
        # forms of the rotation matrix and the quaternion product.
        self._mix = torch.tensor([[-1.0, -1.0, -1.0, -1.0], [0.0, -arm, 0.0, arm], [arm, 0.0, -arm, 0.0],
                                  [1.0, -1.0, 1.0, -1.0]], dtype=_DTYPE, device=dev)
        self._rotation_m = _ROTATION_FORM[_DTYPE].to(dev)
        self._quat_mul_m = _bilinear(quat_multiply, 4, 4).to(dev)
        # Command FIFO [depth, rotor, env]; _fifo_index[h] picks, when the head is at h, each vehicle's
        # command from `latency` steps ago (flat indices into the FIFO).
        depth = r.latency_steps[1] + 1
        self._fifo = zeros(depth, 4, n)
        self._fifo_index = zeros(depth, 4 * n, dtype=torch.int64)
        self._head = 0
        # Estimator error, rows: position 0:3, velocity 3:6, attitude (rotation vector, body) 6:9, rate 9:12;
        # first-order Gauss–Markov per row (the rate's with zero correlation time: white), advanced lazily
        # by estimate().
        self._err = zeros(12, n)
        self._err_sigma = torch.tensor([r.pos_sigma_m] * 2 + [r.pos_down_sigma_m] + [r.vel_sigma_mps] * 3
                                       + [r.att_sigma_rad] * 3 + [r.rate_sigma_radps] * 3,
                                       dtype=torch.float64, device=dev)[:, None]
        self._err_tau_s = torch.tensor([r.pos_tau_s] * 3 + [r.vel_tau_s] * 3 + [r.att_tau_s] * 3 + [0.0] * 3,
                                       dtype=torch.float64, device=dev)[:, None]
        self.steps = 0
        self._noise_step = 0

        identity = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=_DTYPE, device=dev)
        self.reset(torch.arange(n, device=dev), zeros(n, 3), zeros(n, 3), identity.expand(n, 4), zeros(n, 3))

    # --- public -----------------------------------------------------------------------------------

    def reset(self, env_ids: torch.Tensor, pos_ned_m: torch.Tensor, vel_ned_mps: torch.Tensor,
              quat: torch.Tensor, rate_frd_radps: torch.Tensor,
              rotor_speed_radps: torch.Tensor | None = None) -> None:
        """Set those vehicles' state (``env_ids`` indices or a [N] bool mask; values as rows for them, or
        broadcastable to them) and redraw their randomised figures, latency and estimator error. Rotor
        speeds default to each vehicle's hover speed; the latency FIFO is filled with the command that
        holds the rotor speeds."""
        ids = torch.as_tensor(env_ids, device=self.device)
        ids = (ids.nonzero() if ids.dtype == torch.bool else ids).to(torch.int64).reshape(-1)
        m = ids.numel()
        if m == 0:
            return
        self._draw_figures(ids)

        def rows(value: torch.Tensor, k: int) -> torch.Tensor:
            return torch.as_tensor(value, dtype=_DTYPE, device=self.device).expand(m, k)

        q = rows(quat, 4)
        self.pos_ned_m[ids] = rows(pos_ned_m, 3)
        self.vel_ned_mps[ids] = rows(vel_ned_mps, 3)
        self.quat[ids] = q / q.norm(dim=-1, keepdim=True)
        self.rate_frd_radps[ids] = rows(rate_frd_radps, 3)
        if rotor_speed_radps is None:
            hover = torch.sqrt(self.mass_kg[ids] * self.gravity_mps2 / (4.0 * self.thrust_coeff[ids]))
            speeds = hover[:, None].expand(m, 4)
        else:
            speeds = rows(rotor_speed_radps, 4).clamp_min(0.0)
        self.rotor_speed_radps[ids] = speeds
        self._fifo[:, :, ids] = (speeds.T / self.max_rotor_speed_radps).clamp(0.0, 1.0)
        x = self._x
        _, force, _ = self._forces(x[6:10, ids], x[3:6, ids] - self._wind[:, ids], x[13:17, ids],
                                   self.thrust_coeff[ids], self.moment_coeff_m[ids], self._neg_drag[ids])
        x[17:20, ids] = force * self._inv_mass[ids]
        self._draw_estimate_error(ids)

    def step(self, motor_cmd: torch.Tensor) -> None:
        """One ``dt_s`` physics step under ``motor_cmd`` [N, 4] (fraction of top rotor speed, clipped to
        0..1, NaN → 0), acted on after each vehicle's latency."""
        n, dt, x = self.num_envs, self.dt_s, self._x
        if motor_cmd.shape != (n, 4):
            raise ValueError(f"motor_cmd must be [{n}, 4], got {list(motor_cmd.shape)}")
        slot = self._fifo[self._head]
        slot.copy_(motor_cmd.T)
        slot.nan_to_num_(nan=0.0).clamp_(0.0, 1.0)
        depth = self._fifo.shape[0]
        if depth > 1:
            cmd = self._fifo.view(-1).index_select(0, self._fifo_index[self._head]).view(4, n)
            self._head = (self._head + 1) % depth
        else:
            cmd = slot
        w = x[13:17]
        delta = cmd * self.max_rotor_speed_radps - w
        w.addcmul_(delta.clamp(min=0.0), self._alpha_up).addcmul_(delta.clamp_(max=0.0), self._alpha_down)

        rot, force, torque = self._forces(x[6:10], x[3:6] - self._wind, w, self.thrust_coeff,
                                          self.moment_coeff_m, self._neg_drag)
        sf = torch.mul(force, self._inv_mass, out=x[17:20])
        accel = (rot * sf[None]).sum(1)                                   # R f, NED
        accel[2] += self.gravity_mps2
        rate = x[10:13]
        torque[2].addcmul_(w.sum(0) * self._neg_drag, rate[2], value=self._arm_sq_m2)   # −c_d l² Σω r
        rate_step = torque * self._rate_gain
        rate_step.addcmul_(rate.roll(-1, 0) * rate.roll(-2, 0), self._gyro_gain)   # (ωy ωz, ωz ωx, ωx ωy)

        x[3:6].add_(accel, alpha=dt)
        rate.add_(rate_step)
        x[0:3].add_(x[3:6], alpha=dt)
        q = self._quat_product(x[6:10], _quat_exp(rate * (0.5 * dt)))
        x[6:10] = q * torch.rsqrt((q * q).sum(0))
        self.steps += 1

    def estimate(self) -> dict[str, torch.Tensor]:
        """The state as a filter would give it: truth plus the estimator-error model, advanced by the
        steps taken since the last call (so it may be called every step or every few). New contiguous
        ``[N, k]`` tensors ``pos_ned_m``, ``vel_ned_mps``, ``quat``, ``rate_frd_radps``."""
        x = self._x
        if not self.randomisation.has_estimate_noise:
            return {"pos_ned_m": x[0:3].T.contiguous(), "vel_ned_mps": x[3:6].T.contiguous(),
                    "quat": x[6:10].T.contiguous(), "rate_frd_radps": x[10:13].T.contiguous()}
        k = self.steps - self._noise_step
        if k > 0:
            keep = torch.exp(-k * self.dt_s / self._err_tau_s)              # 0 for the white rows
            self._err.mul_(keep.to(_DTYPE)).add_(self._randn(self._err.shape)
                                                 * (self._err_sigma * torch.sqrt(1.0 - keep * keep)).to(_DTYPE))
            self._noise_step = self.steps
        err = self._err
        quat = self._quat_product(x[6:10], _quat_exp(0.5 * err[6:9]))
        return {"pos_ned_m": (x[0:3] + err[0:3]).T.contiguous(), "vel_ned_mps": (x[3:6] + err[3:6]).T.contiguous(),
                "quat": quat.T.contiguous(), "rate_frd_radps": (x[10:13] + err[9:12]).T.contiguous()}

    # --- internals (component-major: [k, M] tensors) -----------------------------------------------

    def _quat_product(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return self._quat_mul_m @ (a[:, None] * b[None]).reshape(16, -1)

    def _forces(self, quat: torch.Tensor, vel_air_ned_mps: torch.Tensor, rotor_speed_radps: torch.Tensor,
                thrust_coeff: torch.Tensor, moment_coeff_m: torch.Tensor,
                neg_drag: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(R [3, 3, M], body FRD force [3, M] in N, torque [3, M] in N m) from rotors and drag."""
        rot = (self._rotation_m @ (quat[:, None] * quat[None]).reshape(16, -1)).view(3, 3, -1)
        v_body = (rot * vel_air_ned_mps[:, None]).sum(0)                           # Rᵀ v
        w = rotor_speed_radps
        rotor = self._mix @ (w * w * thrust_coeff)                                  # −ΣT, τx, τy, ±ΣT
        speed_sum = w.sum(0)
        force = v_body * (speed_sum * neg_drag)                                    # rotor drag, x and y
        force[2] = rotor[0]
        torque = rotor[1:4]
        torque[2] *= moment_coeff_m
        if self.fuselage_drag_kgpm:
            force.addcmul_(v_body, _norm(v_body), value=-self.fuselage_drag_kgpm)
        if self.rolling_moment_coeff:
            torque[0:2].addcmul_(v_body[0:2], speed_sum, value=-self.rolling_moment_coeff)
        return rot, force, torque

    def _randn(self, shape: torch.Size | tuple[int, ...]) -> torch.Tensor:
        return torch.randn(shape, generator=self.generator, dtype=_DTYPE, device=self.device)

    def _scale(self, frac: float, shape: tuple[int, ...]) -> torch.Tensor:
        """Factors uniform in [1 − frac, 1 + frac]."""
        u = torch.rand(shape, generator=self.generator, dtype=_DTYPE, device=self.device)
        return 1.0 + frac * (2.0 * u - 1.0)

    def _draw_figures(self, ids: torch.Tensor) -> None:
        r, mdl, m, dt = self.randomisation, self.model, ids.numel(), self.dt_s
        # Columns: mass, inertia x y z, thrust and moment coefficients, spin-up and spin-down time
        # constants, rotor drag; one uniform draw scaled to each figure's [1 − f, 1 + f].
        frac = torch.tensor([r.mass_frac] + [r.inertia_frac] * 3 + [r.thrust_coeff_frac, r.moment_coeff_frac]
                            + [r.motor_tau_frac] * 2 + [r.rotor_drag_frac], dtype=_DTYPE, device=self.device)
        nominal = torch.tensor([mdl.mass_kg, *mdl.inertia_kgm2, mdl.thrust_coeff, mdl.moment_coeff_m,
                                mdl.motor_tau_up_s, mdl.motor_tau_down_s, mdl.rotor_drag_coeff],
                               dtype=_DTYPE, device=self.device)
        u = torch.rand(m, 9, generator=self.generator, dtype=_DTYPE, device=self.device)
        fig = (nominal * (1.0 + frac * (2.0 * u - 1.0))).T                          # [9, m]
        mass, inertia, thrust, moment, tau_up, tau_down, drag = fig[0], fig[1:4], *fig[4:9]
        self.mass_kg[ids] = mass
        self._inertia[:, ids] = inertia
        self.thrust_coeff[ids] = thrust
        self.moment_coeff_m[ids] = moment
        self.motor_tau_up_s[ids] = tau_up
        self.motor_tau_down_s[ids] = tau_down
        self.rotor_drag_coeff[ids] = drag
        lo, hi = r.latency_steps
        latency = torch.randint(lo, hi + 1, (m,), generator=self.generator, device=self.device)
        self.latency_steps[ids] = latency

        self._inv_mass[ids] = 1.0 / mass
        # Exact discretisation of the first-order lag over one step (float64 for the small exponent).
        alpha = (-torch.expm1(-dt / torch.stack((tau_up, tau_down)).double())).to(_DTYPE)
        self._alpha_up[ids] = alpha[0]
        self._alpha_down[ids] = alpha[1]
        self._neg_drag[ids] = -drag
        self._rate_gain[:, ids] = dt / inertia
        self._gyro_gain[:, ids] = -dt * (inertia.roll(-2, 0) - inertia.roll(-1, 0)) / inertia
        depth, n = self._fifo.shape[0], self.num_envs
        slot = (torch.arange(depth, device=self.device)[:, None] - latency[None]) % depth    # [depth, m]
        within = torch.arange(4, device=self.device)[:, None] * n + ids[None]              # [4, m]
        self._fifo_index.view(depth, 4, n)[:, :, ids] = slot[:, None] * (4 * n) + within[None]

    def _draw_estimate_error(self, ids: torch.Tensor) -> None:
        """Start those vehicles' error processes from their stationary distribution."""
        self._err[:, ids] = self._err_sigma.to(_DTYPE) * self._randn((12, ids.numel()))


def _norm(v: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the rows of [k, M]: torch's vector_norm along dim 0 is ~100× slower on CPU."""
    return (v * v).sum(0).sqrt_()


def _quat_exp(half_rotvec: torch.Tensor) -> torch.Tensor:
    """[3, M] half rotation vectors (axis × angle / 2) → [4, M] unit quaternions (x, y, z, w)."""
    half = _norm(half_rotvec)
    # sin(h)/h is 1 at h = 0; the floor keeps 0/0 out without a branch.
    return torch.cat((half_rotvec * (torch.sin(half) / half.clamp_min(1e-20)), torch.cos(half)[None]))
