"""The paper's open-loop baseline (Sec. 7.4): offline trajectory optimisation, then blind execution.

Given the desired object trajectory (the task's reference angles), one convex program
over the whole horizon chooses the contact forces ``lambda_k = (f_1, f_2, W_c)`` at every
step k, as in the control QP (:mod:`agents.qp.controller`): the table's force on each
end of the pivot edge (task frame) and the cup's wrench on the block (contact frame,
about the lip). It keeps the contacts farthest from their limits, in the spirit of the
robustness criteria of the paper's ref. [34]: per step a margin ``t_k >= 0`` (N) that
every limit keeps,

* the edge's octagonal friction cones (eq. 9) and normal-force thresholds (eq. 10),
* the seal's wrench limits (eq. 8, ``b - A W_c >= t_k``, rows scaled to the vacuum force),
* the cup's push limit ``F_max - F_z >= t_k``,

subject to the block's quasi-static force balance at the planned angle (eq. 13), the
cup's fixed torsion (Sec. 7.1) and the cup's calibrated range: each wrench axis within
the calibration data's central quantiles, where the cup model is fitted (outside it the
model extrapolates, and a plan there asks the real cup for wrenches it cannot deliver).
It maximises the mean margin less a penalty on the forces' magnitude (as the paper's
controller avoids crushing, eq. 17's ``Q_lambda``: in these linear criteria pressing
harder always looks more robust) and on their change between steps (eq. 16's spirit).

From each planned cup wrench the calibrated cup model (the QP agent's
:class:`~agents.qp.cup_model.LocallyLinearCupModel`, the same data and fit) gives the
cup's displacement, ``X_k = X(W_k)`` (Sec. 4, its inverse query), and the wrist pose
follows: contact frame at the planned angle, then X, then the tool offset. The agent
then replays those poses open loop: each action is the twist increment from its own
commanded pose (not the observed one) to the next planned pose, clipped to the
per-step bounds; the observation is ignored after the first step.

``replay`` says where the commanded pose starts. ``"absolute"`` (the paper's: a
position-controlled robot executing the planned trajectory in its own, believed, frame)
starts it at the wrist pose the robot reads at the first step, after the approach and
seal: the plan's poses are then reached as planned in the believed frame, and a table
that is not where the robot believes it leaves the cup stretched or pressed by the
error from the first step on. ``"relative"`` starts it at the nominal start pose, so
the plan's increments are replayed from wherever the seal happened; the approach then
absorbs a table error before the first increment.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from agents.qp.agent import CalibrationSource, calibration_dataset, split_calibration, task_preset
from agents.qp.config import QPAgentConfig, agent_preset, load_agent_config
from agents.qp.cup_model import LocallyLinearCupModel
from agents.qp.kinematics import BlockTiltKinematics, wrist_twist
from suction_gym.calibration.dataset import CalibrationDataset
from suction_gym.config import ConfigError, load_preset_config
from suction_gym.mechanics.contact import octagon_directions
from suction_gym.mechanics.rotations import quat_to_matrix, rotvec_to_matrix
from suction_gym.spaces import OBS_SLICES
from suction_gym.tasks import Task

Array = NDArray[np.float64]

#: The default preset (``agents/presets/open_loop.yaml``).
DEFAULT_PRESET = "open_loop"


@dataclass(frozen=True)
class OpenLoopConfig:
    """The open-loop planner (SI units).

    Attributes:
        qp_config: the QP agent's config file whose calibration and cup model the
            planner uses, a YAML path or an agent preset name (None: the ``qp`` preset).
        calibration: overrides of that config's ``calibration`` section (e.g. progress).
        edge_friction: the edge cones' coefficient (eq. 9); None: the task's.
        normal_force / late_normal_force / late_angle_deg: eq. 10's threshold per edge
            end, N, before and after ``late_angle_deg`` of tilt (as the QP agent).
        max_push_force: the cup's push limit, N (the reward's crush threshold).
        smoothness_weight: weight of the forces' change between steps, per (F_vac)^2.
        force_weight: weight of the forces' magnitude per step, per (F_vac)^2, against the
            margin (per F_vac): what one more newton of margin is worth.
        torque_length: m per unit of torque in the penalties (N m / length = N).
        fixed_torsion: keep the cup's torque about the contact normal at zero.
        wrench_quantile: the cup wrench stays within the calibration data's
            ``[q, 1 - q]`` quantiles per axis (None: no range).
        solver: the cvxpy solver.
        replay: ``"absolute"`` (the planned poses in the believed frame, from the wrist pose
            read at the first step; the paper's) or ``"relative"`` (the plan's increments from
            wherever the seal happened); see the module docstring.
    """

    qp_config: str | None = None
    calibration: dict[str, Any] = field(default_factory=dict)
    edge_friction: float | None = 1.0
    normal_force: float = 4.0
    late_normal_force: float = 1.5
    late_angle_deg: float = 40.0
    max_push_force: float = 20.0
    smoothness_weight: float = 1.0
    force_weight: float = 0.1
    torque_length: float = 0.01245
    fixed_torsion: bool = True
    wrench_quantile: float | None = 0.02
    solver: str = "CLARABEL"
    replay: str = "absolute"

    def __post_init__(self) -> None:
        if self.replay not in ("absolute", "relative"):
            raise ConfigError(f"open loop replay must be 'absolute' or 'relative', got {self.replay!r}")
        if self.max_push_force <= 0.0:
            raise ConfigError(f"open loop max_push_force must be positive, got {self.max_push_force}")
        if min(self.smoothness_weight, self.force_weight) < 0.0:
            raise ConfigError("open loop smoothness_weight and force_weight must be >= 0")
        if self.solver.upper() not in cp.installed_solvers():
            raise ConfigError(f"open loop solver {self.solver!r} is not installed; have {cp.installed_solvers()}")


def load_open_loop_config(source: str | Path | OpenLoopConfig | dict[str, Any] | None = None,
                          **overrides: Any) -> OpenLoopConfig:
    """The config from a YAML path, a preset name, a mapping or the ``open_loop`` preset, with ``overrides``.

    A YAML (preset or file) holds what differs from :class:`OpenLoopConfig`'s defaults.
    """
    return load_preset_config(OpenLoopConfig, source, overrides, preset=agent_preset, default=DEFAULT_PRESET,
                              label="open loop config")


@dataclass
class OpenLoopPlan:
    """The offline plan: per step k the angle, forces, margin, cup displacement and wrist pose."""

    angles: Array  # (N,) rad
    forces: Array  # (N, 12): f_1, f_2 (task frame), W_c (contact frame, about the lip)
    margins: Array  # (N,) N
    displacements: Array  # (N, 6) X_k = X(W_k)
    wrist_positions: Array  # (N, 3) task frame
    wrist_rotations: Array  # (N, 3, 3)
    status: str
    solve_time: float  # s, the convex program (build, canonicalise, solve)
    model_time: float  # s, the cup model's queries and the poses
    residuals: dict[str, float]

    @property
    def planning_time(self) -> float:
        """The whole offline computation, s."""
        return self.solve_time + self.model_time


class OpenLoopPlanner:
    """Plans the contact forces over the horizon and the wrist motion from them (module docstring)."""

    def __init__(self, task: Task, model: LocallyLinearCupModel, config: OpenLoopConfig,
                 wrench_range: tuple[Array, Array] | None = None) -> None:
        self.task = task
        self.model = model
        self.config = config
        self.wrench_range = wrench_range
        self.kin = BlockTiltKinematics(task)
        self.mu = float(task.friction if config.edge_friction is None else config.edge_friction)

    def thresholds(self, angles: Array) -> Array:
        """Eq. 10's edge threshold at each planned angle."""
        c = self.config
        return np.where(angles >= np.deg2rad(c.late_angle_deg), c.late_normal_force, c.normal_force)

    def limit_rows(self) -> tuple[Array, Array]:
        """``(G, h0)``: the per-step limits as ``G lambda + t <= h0 (+ threshold terms)``, one row each.

        Rows: both edge ends' cones (eq. 9, 8 each), both normal thresholds (eq. 10,
        ``h`` filled in per step), the seal (eq. 8, 19) and the push limit.
        """
        D = octagon_directions()
        seal = self.task.seal
        rows, h = [], []
        for end in (0, 1):
            cone = np.zeros((8, 12))
            cone[:, 3 * end:3 * end + 2] = D  # eq. 9: d_k . f_t - mu f_z + t <= 0
            cone[:, 3 * end + 2] = -self.mu
            rows.append(cone)
            h.append(np.zeros(8))
        for end in (0, 1):
            normal = np.zeros((1, 12))
            normal[0, 3 * end + 2] = -1.0  # eq. 10: thr - f_z + t <= 0
            rows.append(normal)
            h.append(np.zeros(1))
        A = np.zeros((len(seal.b), 12))
        A[:, 6:12] = np.asarray(seal.A)  # eq. 8: A W + t <= b
        rows.append(A)
        h.append(np.asarray(seal.b, dtype=np.float64))
        push = np.zeros((1, 12))
        push[0, 8] = 1.0  # F_z + t <= F_max
        rows.append(push)
        h.append(np.array([self.config.max_push_force]))
        return np.vstack(rows), np.concatenate(h)

    def solve_forces(self, angles: Array) -> tuple[Array, Array, str, dict[str, float]]:
        """The convex program over the horizon; returns forces (N, 12), margins (N,), status, residuals."""
        c = self.config
        n = len(angles)
        states = [self.kin.state(float(a), self.task.initial_wrist_position, np.eye(3)) for a in angles]
        T = sp.block_diag([sp.csr_matrix(self.kin.object_wrench_map(s)) for s in states], format="csr")
        gravity = np.tile(self.kin.gravity_wrench(), n)
        G, h0 = self.limit_rows()
        m = G.shape[0]
        threshold_rows = np.zeros(m)
        threshold_rows[16:18] = -1.0  # rows 16, 17: thr - f_z + t <= 0  ->  h = -thr
        h = (h0[None, :] + threshold_rows[None, :] * self.thresholds(angles)[:, None]).ravel()
        G_all = sp.kron(sp.identity(n, format="csr"), sp.csr_matrix(G), format="csr")
        ones = sp.kron(sp.identity(n, format="csr"), sp.csr_matrix(np.ones((m, 1))), format="csr")
        scale = np.array([1.0] * 9 + [1.0 / c.torque_length] * 3) / self.task.seal.vacuum_force
        S = sp.kron(sp.identity(n), sp.diags(scale), format="csr")
        diff = sp.diags([np.ones(n - 1), -np.ones(n - 1)], [1, 0], shape=(n - 1, n), format="csr")
        Dlam = sp.kron(diff, sp.diags(scale), format="csr")
        lam = cp.Variable(12 * n, name="lambda")
        t = cp.Variable(n, name="margin")
        F_vac = self.task.seal.vacuum_force
        objective = (cp.sum(t) / (n * F_vac)
                     - c.smoothness_weight * cp.sum_squares(Dlam @ lam)  # in the spirit of eq. 16
                     - c.force_weight / n * cp.sum_squares(S @ lam))  # eq. 17's Q_lambda: no crushing
        constraints = [
            T @ lam + gravity == 0,  # eq. 13 at every planned angle
            G_all @ lam + ones @ t <= h,  # eq. 8-10 and the push limit, each by the margin t_k
            t >= 0,  # the limits themselves hold
        ]
        if c.fixed_torsion:
            constraints.append(lam[11::12] == 0)  # the cup is 5-D compliant (Sec. 7.1)
        if self.wrench_range is not None:
            low, high = self.wrench_range
            W = cp.reshape(lam, (n, 12), order="C")[:, 6:12]
            constraints += [W >= np.tile(low, (n, 1)), W <= np.tile(high, (n, 1))]  # the calibrated range
        problem = cp.Problem(cp.Maximize(objective), constraints)
        problem.solve(solver=c.solver.upper())
        if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or lam.value is None:
            raise RuntimeError(f"open-loop plan: the convex program is {problem.status}")
        forces = lam.value.reshape(n, 12)
        margins = t.value.copy()
        residuals = {
            "force_balance": float(np.max(np.abs(T @ lam.value + gravity))),
            "limits": float(np.max(G_all @ lam.value + ones @ margins - h)),
            "min_margin": float(margins.min()),
        }
        if self.wrench_range is not None:
            low, high = self.wrench_range
            residuals["wrench_range"] = float(max(np.max(low - forces[:, 6:12]), np.max(forces[:, 6:12] - high)))
        return forces, margins, str(problem.status), residuals

    def wrist_poses(self, angles: Array, forces: Array) -> tuple[Array, Array, Array]:
        """Cup displacements and wrist poses: contact frame at the angle, then ``X(W)``, then the tool offset."""
        X = np.atleast_2d(self.model.displacement(forces[:, 6:12]))
        positions = np.empty((len(angles), 3))
        rotations = np.empty((len(angles), 3, 3))
        t_tool = np.asarray(self.task.tool_from_rigid_end, dtype=np.float64)
        for k, angle in enumerate(angles):
            s = self.kin.state(float(angle), self.task.initial_wrist_position, np.eye(3))
            R_re = s.contact_rotation @ rotvec_to_matrix(X[k, 3:])  # the rigid end: R_c R_X
            p_re = s.contact_position + s.contact_rotation @ X[k, :3]  # p_c + R_c p_X
            rotations[k] = R_re  # the tool frame's axes are the rigid end's
            positions[k] = p_re - R_re @ t_tool
        return X, positions, rotations

    def plan(self) -> OpenLoopPlan:
        """The whole offline computation for the task's reference."""
        angles = np.asarray(self.task.reference_angles, dtype=np.float64)
        start = time.perf_counter()
        forces, margins, status, residuals = self.solve_forces(angles)
        solved = time.perf_counter()
        X, positions, rotations = self.wrist_poses(angles, forces)
        done = time.perf_counter()
        return OpenLoopPlan(angles, forces, margins, X, positions, rotations, status, solved - start, done - solved,
                            residuals)


class OpenLoopAgent:
    """Plans offline at ``reset`` and replays the wrist poses open loop (see the module docstring).

    Args:
        config: an :class:`OpenLoopConfig`, a YAML path, a preset name or a mapping, or None
            for the ``open_loop`` preset (``agents/presets/open_loop.yaml``).
        calibration: the cup's calibration data: a
            :class:`~suction_gym.calibration.dataset.CalibrationDataset` or its file; or a
            mapping, taken as the config's ``calibration`` overrides; None: the QP agent
            config's, by default :func:`suction_gym.calibration.calibration_for_task`
            for the env's task preset.
        **overrides: overrides of the config's fields.

    ``plan`` holds the last plan; ``info`` the step's planned wrench and angle.
    """

    name = "open_loop"

    def __init__(self, config: OpenLoopConfig | str | Path | dict[str, Any] | None = None,
                 calibration: CalibrationSource = None, **overrides: Any) -> None:
        dataset, calibration_overrides = split_calibration(calibration)
        if calibration_overrides:
            overrides["calibration"] = calibration_overrides
        self.config = load_open_loop_config(config, **overrides)
        self.calibration: CalibrationDataset | None = dataset
        self.task: Task | None = None
        self.model: LocallyLinearCupModel | None = None
        self.plan: OpenLoopPlan | None = None
        self.wrench_range: tuple[Array, Array] | None = None
        self.info: dict[str, Any] = {}
        self._model_key: tuple[Any, ...] | None = None
        self._plan_key: tuple[Any, ...] | None = None
        self._step = 0
        self._position = np.zeros(3)
        self._rotation = np.eye(3)

    def qp_config(self) -> QPAgentConfig:
        """The QP agent's config whose calibration and cup model the planner shares."""
        overrides = {"calibration": self.config.calibration} if self.config.calibration else {}
        return load_agent_config(self.config.qp_config, **overrides)

    def reset(self, env: Any) -> None:
        """Read the nominal task, load the cup model and plan (once per task)."""
        task: Task = env.unwrapped.task
        if getattr(task, "effector", "suction_cup") != "suction_cup":
            raise ConfigError(f"the open-loop planner needs the suction cup, the task has {task.effector!r}")
        self.task = task
        qp = self.qp_config()
        if self.calibration is not None:
            model_key: tuple[Any, ...] = ("given", id(self.calibration), repr(qp.model))
        else:
            model_key = (task_preset(task), repr(qp.calibration), repr(qp.model))
        if self.model is None or self._model_key != model_key:
            dataset = self.calibration if self.calibration is not None else calibration_dataset(qp, task_preset(task))
            self.model = LocallyLinearCupModel.from_dataset(dataset, method=qp.model.method, **qp.model.options)
            q = self.config.wrench_quantile
            self.wrench_range = None if q is None else (np.quantile(dataset.W, q, axis=0),
                                                        np.quantile(dataset.W, 1.0 - q, axis=0))
            self._model_key = model_key
            self._plan_key = None
        plan_key = (id(task), task.name, task.finger_offset, task.tilt_direction, task.target_angle)
        if self.plan is None or self._plan_key != plan_key:
            self.plan = OpenLoopPlanner(task, self.model, self.config, self.wrench_range).plan()
            self._plan_key = plan_key
        self._step = 0
        self._position = np.asarray(task.initial_wrist_position, dtype=np.float64).copy()
        self._rotation = quat_to_matrix(task.initial_wrist_quat)
        self.info = {"planning_time": self.plan.planning_time}

    def _start_from(self, obs: NDArray[np.floating]) -> None:
        """``replay: absolute``: the commanded pose starts where the robot reads its wrist after sealing."""
        self._position = np.asarray(obs[OBS_SLICES["wrist_pos"]], dtype=np.float64).copy()
        self._rotation = quat_to_matrix(np.asarray(obs[OBS_SLICES["wrist_quat"]], dtype=np.float64))

    def act(self, obs: NDArray[np.floating]) -> NDArray[np.float32]:
        """The twist increment from the commanded pose to the next planned pose (``obs`` read at step 0 only)."""
        assert self.task is not None and self.plan is not None, "call reset(env) before act()"
        plan = self.plan
        if self._step == 0 and self.config.replay == "absolute":
            self._start_from(obs)
        k = min(self._step, len(plan.angles) - 1)
        twist = wrist_twist(self._position, self._rotation, plan.wrist_positions[k], plan.wrist_rotations[k])
        scale = np.asarray(self.task.action_scale)
        action = np.clip(twist / scale, -1.0, 1.0)
        applied = action * scale  # the environment applies p += v, R = exp([w]) R
        self._position = self._position + applied[:3]
        self._rotation = rotvec_to_matrix(applied[3:]) @ self._rotation
        self._step += 1
        self.info = {"planned_angle": float(plan.angles[k]), "planned_forces": plan.forces[k].copy(),
                     "planned_displacement": plan.displacements[k].copy(),
                     "clipped": bool(np.any(np.abs(twist / scale) > 1.0)), "planning_time": plan.planning_time}
        return action.astype(np.float32)


def make_agent(model: str | None = None, **kwargs: Any) -> OpenLoopAgent:
    """Registry factory (``--agent open_loop``): ``model`` is an optional config YAML (default ``open_loop.yaml``)."""
    return OpenLoopAgent(model, **kwargs)
