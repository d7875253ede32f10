"""A DPP cvxpy problem compiled once, solved fast by DAQP on its own problem matrices.

cvxpy compiles a DPP problem into an affine map from the parameter vector to the data
of a standard-form QP,

    minimise ½ xᵀ P x + qᵀ x   subject to   A_eq x + b_eq = 0,   A_in x + b_in >= 0,

where x stacks the problem's variables and the auxiliary ones its canonicalisation
adds (solving through ``prob.solve()`` costs milliseconds per solve, nearly all of it
Python; ``scripts/bench_agent.py`` measures both paths). :class:`CompiledQP` takes that
map once (``prob.get_problem_data``), keeps only the tensor rows that parameters or constants
touch, and per solve does one sparse matrix-vector product into preallocated dense
arrays and one call of the dense active-set solver DAQP. The same problem can still
be solved through ``prob.solve`` (Clarabel, CVXOPT, OSQP) for cross-checks and as a
fallback; both paths see exactly the same problem. With :meth:`CompiledQP.use_kernels` the
product and scatter are one compiled call (:func:`agents.qp.step_kernels.qp_matrices`), and the
QP agent's compiled step writes the parameters in place (:attr:`CompiledQP.parameter_vector`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import daqp
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from agents.qp import step_kernels

#: DAQP's exit flags that mean a usable solution (optimal, soft-optimal).
_DAQP_OK = (1, 2)
#: DAQP ``sense`` flags.
_EQUALITY = 5
_INEQUALITY = 0
_INFINITY = 1e30


@dataclass
class QPResult:
    """One solve: the variables' values (None when it failed), status and timing."""

    values: dict[str, NDArray[np.float64]] | None
    status: str
    ok: bool
    backend: str
    solve_time: float  # s, the whole call (matrices + solver)
    solver_time: float = 0.0  # s, inside the solver only
    objective: float = float("nan")
    info: dict[str, float] = field(default_factory=dict)


class CompiledQP:
    """A DPP problem, compiled once, with a fast DAQP path and cvxpy backends.

    Args:
        problem: the problem; must be DPP (asserted) and a QP (quadratic objective,
            affine constraints).
        variables: the variables to return by name.
    """

    def __init__(self, problem: cp.Problem, variables: dict[str, cp.Variable]) -> None:
        assert problem.is_dpp(), "the QP must be DPP, or it recompiles at every solve (~15 ms)"
        self.problem = problem
        self.variables = dict(variables)
        start = time.perf_counter()
        data, _, _ = problem.get_problem_data(cp.CLARABEL)
        self.compile_time = time.perf_counter() - start
        prog = data[cp.settings.PARAM_PROB]
        self._prog = prog
        n = int(prog.x.size)
        self.n = n
        dims = prog.cone_dims
        if dims.soc or dims.exp or dims.psd or getattr(dims, "p3d", None):
            raise ValueError("CompiledQP needs a QP: only equality and inequality constraints")
        self.n_eq, self.n_in = int(dims.zero), int(dims.nonneg)
        m = self.n_eq + self.n_in
        self.m = m
        if prog.P is None:
            raise ValueError("CompiledQP needs a quadratic objective")
        # Parameter vector layout (the constant 1 sits at its own column).
        self._n_params = int(prog.total_param_size) + 1
        self._param_slices: dict[int, tuple[cp.Parameter, int, int]] = {}
        self._const_col = None
        for param_id, col in prog.param_id_to_col.items():
            if param_id in prog.id_to_param:
                param = prog.id_to_param[param_id]
                self._param_slices[param.id] = (param, int(col), int(col + param.size))
            else:
                self._const_col = int(col)
        self._values: dict[int, object] = {}
        if self._const_col is None:
            self._const_col = self._n_params - 1
        self._param_vec = np.zeros(self._n_params)
        self._param_vec[self._const_col] = 1.0
        # Dense targets: P (n x n), q (n + 1, the last entry the constant offset), A|b (m x (n + 1)).
        self._P = np.zeros((n, n), order="F")
        self._q = np.zeros(n + 1)
        self._Ab = np.zeros((m, n + 1), order="F")
        blocks, targets = [], []
        for name, tensor, dense in (("P", prog.P, self._P), ("q", prog.q, self._q), ("A", prog.A, self._Ab)):
            tensor = sp.csr_array(tensor)
            rows = np.flatnonzero(np.diff(tensor.indptr))
            if name == "P":
                # DAQP needs the full symmetric H: mirror P if cvxpy kept only one triangle
                i, j = rows % n, rows // n
                if not (np.any(i > j) and np.any(i < j)):
                    off = i != j
                    blocks.append(tensor[rows])
                    targets.append((dense, rows))
                    blocks.append(tensor[rows[off]])
                    targets.append((dense, j[off] + n * i[off]))
                    continue
            blocks.append(tensor[rows])
            targets.append((dense, rows))
        self._tensor = sp.csr_array(sp.vstack(blocks, format="csr"))
        self._targets = []
        offset = 0
        for dense, rows in targets:
            self._targets.append((dense.reshape(-1, order="F"), rows, slice(offset, offset + rows.size)))
            offset += rows.size
        # the same scatter for the compiled kernel: each tensor row's dense target (0 P, 1 q, 2 A|b) and entry
        which = {id(self._P): 0, id(self._q): 1, id(self._Ab): 2}
        row_target = np.concatenate([np.full(rows.size, which[id(dense)], dtype=np.int64) for dense, rows in targets])
        row_flat = np.concatenate([np.asarray(rows, dtype=np.int64) for _, rows in targets])
        # P's tensor holds each entry once per symmetric position (cvxpy's full P); check layout.
        self._var_cols = {}
        for name, var in self.variables.items():
            col = prog.var_id_to_col[var.id]
            self._var_cols[name] = (int(col), int(col + var.size), var.shape)
        # the variables as views of DAQP's solution (a new array per solve): vectors as slices, others reshaped
        self._var_views = [(name, slice(start, stop), None if len(shape) == 1 else shape)
                           for name, (start, stop, shape) in self._var_cols.items()]
        self._sense = np.concatenate([np.full(self.n_eq, _EQUALITY, dtype=np.int32),
                                      np.full(self.n_in, _INEQUALITY, dtype=np.int32)])
        self._upper = np.zeros(m)
        self._lower = np.zeros(m)
        self._upper[self.n_eq:] = _INFINITY
        self.last_x: NDArray[np.float64] | None = None
        #: whether :meth:`matrices` runs the compiled kernel (:func:`agents.qp.step_kernels.qp_matrices`) in place of
        #: scipy's sparse product and numpy's scatter (same sums in the same order); see :meth:`use_kernels`
        self.kernels = False
        tensor = self._tensor
        # the compiled path writes A row-major (what DAQP reads without a copy) and b apart: Ab's F-order entry
        # r = i + m j goes to A[i, j] (target 2, entry i n + j) or, for j = n, to b[i] (target 3)
        in_ab = row_target == 2
        i, j = row_flat[in_ab] % m, row_flat[in_ab] // m
        row_target[in_ab] = np.where(j < n, 2, 3)
        row_flat[in_ab] = np.where(j < n, i * n + j, i)
        self._A_rows = np.zeros((m, n))
        self._b_rows = np.zeros(m)
        self._kernel_args = (tensor.data.astype(np.float64), tensor.indices.astype(np.int64),
                             tensor.indptr.astype(np.int64), self._param_vec, row_target, row_flat,
                             self._P.reshape(-1, order="F"), self._q, self._A_rows.reshape(-1), self._b_rows,
                             self._upper, self._lower, self.n_eq)
        self._q_head = self._q[:-1]
        #: ids of the Parameters given a value (the values themselves live in the parameter vector)
        self._assigned: set[int] = set()
        #: a condensed solve of this problem (:class:`agents.qp.condensed.CondensedControl`) that
        #: :meth:`solve_daqp` tries first on the compiled path; None: the full problem only
        self.condensed: Any = None

    def use_kernels(self, on: bool = True) -> None:
        """Build the QP data with the compiled kernel (needs numba) or, ``on`` False, with scipy and numpy."""
        if on and not step_kernels.COMPILED:
            raise ValueError("the compiled QP data path needs numba, which is not installed (pip install numba)")
        self.kernels = bool(on)

    def parameter_offset(self, param: cp.Parameter) -> int:
        """Where ``param``'s values start in the parameter vector (column-major, cvxpy's layout)."""
        return self._param_slices[param.id][1]

    @property
    def parameter_vector(self) -> NDArray[np.float64]:
        """The parameter vector the QP data are built from (written in place by the step kernels)."""
        return self._param_vec

    def daqp_problem(self) -> tuple[NDArray[np.float64], ...]:
        """``daqp.solve``'s arguments ``(H, f, A, upper, lower, sense)`` as the last DAQP solve had them (views)."""
        A = self._A_rows if self.kernels else self._Ab[:, :-1]
        return self._P, self._q_head, A, self._upper, self._lower, self._sense

    def mark_assigned(self, params: list[cp.Parameter]) -> None:
        """Record that ``params`` were written straight into :attr:`parameter_vector`."""
        self._assigned.update(param.id for param in params)

    def value(self, param: cp.Parameter) -> NDArray[np.float64] | float:
        """``param``'s current value, read back from the parameter vector."""
        _, start, stop = self._param_slices[param.id]
        if param.shape == ():
            return float(self._param_vec[start])
        return self._param_vec[start:stop].reshape(param.shape, order="F").copy()

    # ------------------------------------------------------------------ data
    def set(self, param: cp.Parameter, value) -> None:
        """Give ``param`` a value: written straight into the parameter vector (no cvxpy checks).

        cvxpy's own ``Parameter.value`` setter validates every assignment and costs more
        than a DAQP solve; the cvxpy backends get the values copied in when they solve.
        """
        _, start, stop = self._param_slices[param.id]
        if stop - start == 1:
            self._param_vec[start] = value
        else:
            self._param_vec[start:stop] = np.ravel(value, order="F")
        self._assigned.add(param.id)

    def copy_parameters(self, other: CompiledQP) -> None:
        """Give the Parameters this problem shares with ``other`` the values ``other`` has."""
        for param_id in other._assigned:
            if param_id in self._param_slices:
                _, start, stop = other._param_slices[param_id]
                _, mine, _ = self._param_slices[param_id]
                self._param_vec[mine:mine + stop - start] = other._param_vec[start:stop]
                self._assigned.add(param_id)

    def sync_parameters(self) -> None:
        """Copy the values given by :meth:`set` (or written in place) into the cvxpy Parameters."""
        for param_id in self._assigned:
            param = self._param_slices[param_id][0]
            param.value = self.value(param)

    def matrices(self) -> tuple[NDArray[np.float64], ...]:
        """The current standard-form data ``(P, q, A_eq, b_eq, A_in, b_in)`` (see the module docstring)."""
        if len(self._assigned) != len(self._param_slices):
            missing = [p.name() for pid, (p, _, _) in self._param_slices.items() if pid not in self._assigned]
            raise ValueError(f"parameters without a value: {missing}")
        if self.kernels:  # DAQP's bounds too
            step_kernels.qp_matrices(*self._kernel_args)
            A, b = self._A_rows, self._b_rows
        else:
            values = self._tensor @ self._param_vec
            for flat, rows, part in self._targets:
                flat[rows] = values[part]
            A, b = self._Ab[:, :-1], self._Ab[:, -1]
        e = self.n_eq
        return self._P, self._q[:-1], A[:e], b[:e], A[e:], b[e:]

    def residuals(self, x: NDArray[np.float64]) -> tuple[float, float]:
        """Largest equality residual and largest inequality violation at the stacked x."""
        _, _, A_eq, b_eq, A_in, b_in = self.matrices()
        eq = float(np.max(np.abs(A_eq @ x + b_eq), initial=0.0))
        ineq = float(np.max(-(A_in @ x + b_in), initial=0.0))
        return eq, max(ineq, 0.0)

    def _split(self, x: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        out = {}
        for name, (start, stop, shape) in self._var_cols.items():
            out[name] = x[start:stop].reshape(shape, order="F").copy()
        return out

    # ------------------------------------------------------------------ solving
    def solve_daqp(self, warm_start: bool = False, condensed: bool = True) -> QPResult:
        """Solve with DAQP on the compiled matrices (the fast path), condensed first if :attr:`condensed` is set."""
        if condensed and self.condensed is not None and self.kernels:
            result = self.condensed.solve(self)
            if result is not None:
                return result
        start = time.perf_counter()
        upper, lower = self._upper, self._lower
        if self.kernels and len(self._assigned) == len(self._param_slices):
            step_kernels.qp_matrices(*self._kernel_args)  # P, q, A, b and DAQP's bounds in one call
            P, q, A = self._P, self._q_head, self._A_rows
        else:
            P, q, A_eq, b_eq, A_in, b_in = self.matrices()
            A = self._Ab[:, :-1]
            b = self._Ab[:, -1]
            if not self.kernels:
                np.negative(b[:self.n_eq], out=upper[:self.n_eq])
                np.negative(b, out=lower)
        kwargs = {}
        if warm_start and self.last_x is not None:
            kwargs["primal_start"] = self.last_x
        x, fval, flag, info = daqp.solve(P, q, A, upper, lower, self._sense, **kwargs)
        elapsed = time.perf_counter() - start
        if self.kernels:
            ok = flag in _DAQP_OK and step_kernels.all_finite(x)
            values = {name: x[part] if shape is None else x[part].reshape(shape, order="F")
                      for name, part, shape in self._var_views} if ok else None
        else:
            ok = flag in _DAQP_OK and bool(np.all(np.isfinite(x)))
            values = self._split(x) if ok else None
        if ok:
            self.last_x = x
        return QPResult(
            values=values,
            status="optimal" if ok else f"daqp_exitflag_{flag}",
            ok=ok,
            backend="daqp",
            solve_time=elapsed,
            solver_time=float(info.get("solve_time", 0.0)) + float(info.get("setup_time", 0.0)),
            objective=float(fval) + float(self._q[-1]) if ok else float("nan"),
            info={"iterations": float(info.get("iterations", 0))},
        )

    def solve_cvxpy(self, solver: str = cp.CLARABEL, **options) -> QPResult:
        """Solve through ``prob.solve`` (compiled once, cached by cvxpy) with a conic/QP solver."""
        start = time.perf_counter()
        self.sync_parameters()
        try:
            self.problem.solve(solver=solver, warm_start=False, **options)
            status = str(self.problem.status)
        except cp.error.SolverError as error:
            status = f"solver_error: {error}"
        elapsed = time.perf_counter() - start
        ok = status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
        values = None
        if ok:
            values = {name: np.array(var.value, dtype=np.float64) for name, var in self.variables.items()}
        stats = self.problem.solver_stats
        return QPResult(
            values=values,
            status=status,
            ok=ok,
            backend=str(solver).lower(),
            solve_time=elapsed,
            solver_time=float(stats.solve_time or 0.0) if stats is not None and ok else 0.0,
            objective=float(self.problem.value) if ok else float("nan"),
        )

    def solve(self, backend: str = "daqp") -> QPResult:
        """Solve with ``backend``: ``"daqp"`` (fast path) or a cvxpy solver name."""
        if backend == "daqp":
            return self.solve_daqp()
        return self.solve_cvxpy(backend.upper())

    def stacked(self, values: dict[str, NDArray[np.float64]]) -> NDArray[np.float64] | None:
        """The stacked x of the named variables when they are all of x (else None)."""
        covered = sum(stop - start for start, stop, _ in self._var_cols.values())
        if covered != self.n:
            return None
        x = np.zeros(self.n)
        for name, (start, stop, _) in self._var_cols.items():
            x[start:stop] = np.ravel(values[name], order="F")
        return x


__all__ = ["CompiledQP", "QPResult"]
