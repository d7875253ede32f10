"""Compiled single-query kernels of the cup model: an exact KD-tree neighbour search and llr's fits.

One ``stiffness(x)`` or ``displacement(w)`` query of :class:`agents.qp.cup_model.LocallyLinearCupModel`
(default ``llr`` method) is a k-nearest-neighbour search, triweight kernel weights, and either a
weighted mean of precomputed 6×6 stiffnesses or a ridge-regularised weighted affine fit (a 7×7
Cholesky solve). In numpy that is about 15 small calls per query, each costing microseconds of
fixed overhead, and the exact search is a scan of all samples. Here each query is one call into
numba-compiled code that writes into scratch arrays, and on large sets the search descends a KD
tree, so its cost grows sub-linearly with the data set.

The tree is built in numpy (:class:`KDTree`): median splits along the widest side of each node's
tight bounding box, leaves of at most ``leaf_size`` points stored contiguously in tree order.
Two exact searches use it. :func:`knn` descends depth-first, nearer child first, pruning nodes
whose box lies no nearer than the current k-th distance; its cost barely grows with the data
set. :func:`knn_scan`, for sets of up to :data:`SCAN_MAX` points, takes a bound from the
subtree around the query and then scans every point in one vectorised pass: on a few thousand
6-D points, where a k of 61 makes the tree visit a third of them anyway, that is faster. Both
return the same neighbour set as a full sort (up to ties at the k-th distance, which llr's
kernel weighs with ~1e-18); distances are plain sums of squared differences, slightly more
accurate than the numpy path's ``|z|² - 2 z·q + |q|²``.

numba is optional at run time: :data:`COMPILED` says whether it imported. Without it the
functions below are plain Python (correct but slow; the tests run them against the compiled
ones) and the model falls back to its numpy path.
"""

from __future__ import annotations

import numpy as np

from agents.qp.jit import COMPILED as COMPILED  # re-exported: callers ask the kernels module
from agents.qp.jit import Array, IntArray
from agents.qp.jit import njit as _njit

#: Depth-first stack size: a balanced tree of 2^60 points is 60 levels deep.
_STACK = 128
#: Largest set searched by :func:`knn_scan` (full scan) rather than :func:`knn` (tree descent): on
#: the project machine the scan is faster at 2,000 points and slower at 12,000 (docs/cup_model.md).
SCAN_MAX = 4096


class KDTree:
    """A KD tree of 6-D points in flat arrays, for the compiled search.

    Attributes:
        points: (n, 6) the points in tree order (each leaf's points contiguous).
        index: (n,) the position in the input of each point in tree order.
        nodes: (n_nodes, 4) ``start, end, left, right`` per node (children -1 at a leaf); node 0 is the root.
        boxes: (n_nodes, 12) the tight bounding box of each node's points, lower corner then upper.
        points_t: (6, n) the points transposed when n <= ``scan_max`` (searched by :func:`knn_scan`),
            else (6, 0) (searched by :func:`knn`).
    """

    def __init__(self, points: Array, leaf_size: int = 16, scan_max: int = SCAN_MAX) -> None:
        points = np.ascontiguousarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[0] == 0 or points.shape[1] != 6:
            raise ValueError(f"points must have shape (n, 6) with n >= 1, got {points.shape}")
        if not np.all(np.isfinite(points)):
            raise ValueError("points must be finite")
        if leaf_size < 1:
            raise ValueError(f"leaf_size must be at least 1, got {leaf_size}")
        n = points.shape[0]
        order = np.arange(n)
        nodes: list[list[int]] = []
        boxes: list[Array] = []

        def build(start: int, end: int, depth: int) -> int:
            node = len(nodes)
            nodes.append([start, end, -1, -1])
            inside = points[order[start:end]]
            lower, upper = inside.min(axis=0), inside.max(axis=0)
            boxes.append(np.concatenate([lower, upper]))
            if end - start > leaf_size and depth < _STACK - 2:
                axis = int(np.argmax(upper - lower))
                if upper[axis] > lower[axis]:  # not all points equal: split at the median
                    middle = (start + end) // 2
                    part = np.argpartition(inside[:, axis], middle - start, kind="introselect")
                    order[start:end] = order[start:end][part]
                    nodes[node][2] = build(start, middle, depth + 1)
                    nodes[node][3] = build(middle, end, depth + 1)
            return node

        build(0, n, 0)
        self.points = np.ascontiguousarray(points[order])
        self.index = order.astype(np.int64)
        self.nodes = np.array(nodes, dtype=np.int64)
        self.boxes = np.ascontiguousarray(np.array(boxes, dtype=np.float64))
        self.leaf_size = leaf_size
        # the transposed points switch the search to knn_scan; empty, to the tree descent
        self.points_t = np.ascontiguousarray(self.points.T) if n <= scan_max else np.empty((6, 0))

    @property
    def args(self) -> tuple[Array, Array, IntArray, IntArray, Array]:
        """The arrays :func:`search` takes before the query: points, points_t, index, nodes, boxes."""
        return self.points, self.points_t, self.index, self.nodes, self.boxes

    def query(self, q: Array, k: int) -> tuple[Array, IntArray]:
        """Squared distances and input indices of the k nearest points to q, nearest first."""
        q = np.ascontiguousarray(q, dtype=np.float64)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must hold six finite numbers, got {q!r}")
        if not 1 <= k <= self.points.shape[0]:
            raise ValueError(f"k must lie in [1, {self.points.shape[0]}], got {k}")
        d2, idx = search(*self.args, q, k)
        order = np.argsort(d2, kind="stable")
        return d2[order], idx[order]


@_njit(cache=True, nogil=True)
def select(d2: Array, idx: IntArray, n: int, k: int) -> float:
    """Reorder ``d2[:n]`` (and ``idx`` with it) so that ``d2[:k]`` hold its k smallest; returns their largest.

    Quickselect (Hoare partitions about the middle element), 1 <= k <= n.
    """
    low, high, target = 0, n - 1, k - 1
    while low < high:
        pivot = d2[(low + high) >> 1]
        a, b = low, high
        while a <= b:
            while d2[a] < pivot:
                a += 1
            while d2[b] > pivot:
                b -= 1
            if a <= b:
                d2[a], d2[b] = d2[b], d2[a]
                idx[a], idx[b] = idx[b], idx[a]
                a += 1
                b -= 1
        if target <= b:
            high = b
        elif target >= a:
            low = a
        else:  # d2[target] == pivot sits between the two parts: in place
            break
    largest = d2[0]
    for j in range(1, k):
        if d2[j] > largest:
            largest = d2[j]
    return largest


@_njit(cache=True, nogil=True)
def knn(points: Array, index: IntArray, nodes: IntArray, boxes: Array, q: Array,
        k: int) -> tuple[Array, IntArray]:
    """Exact k nearest neighbours of q: (squared distances, input indices), in no particular order.

    Candidates nearer than the current bound go into a buffer of 2k; when it is full, a
    quickselect keeps the k nearest and the bound drops to the farthest of them. Cheaper
    than a heap, whose every insertion is a chain of unpredictable branches.
    """
    dim = 6  # a literal: the compiler unrolls the distance loops
    capacity = 2 * k
    buffer_d = np.empty(capacity)
    buffer_i = np.empty(capacity, dtype=np.int64)
    count = 0
    bound = np.inf  # squared distance from q that no point among the k nearest reaches
    stack_node = np.empty(_STACK, dtype=np.int64)
    stack_bound = np.empty(_STACK)
    stack_node[0] = 0
    stack_bound[0] = 0.0
    top = 1
    while top > 0:
        top -= 1
        if stack_bound[top] >= bound:
            continue
        node = stack_node[top]
        left = nodes[node, 2]
        if left < 0:  # a leaf: scan its points
            for p in range(nodes[node, 0], nodes[node, 1]):
                d2 = 0.0
                for j in range(dim):
                    diff = points[p, j] - q[j]
                    d2 += diff * diff
                if d2 < bound:
                    if count == capacity:
                        bound = select(buffer_d, buffer_i, count, k)
                        count = k
                        if not d2 < bound:
                            continue
                    buffer_d[count] = d2
                    buffer_i[count] = p
                    count += 1
            continue
        right = nodes[node, 3]
        bound_left = 0.0
        bound_right = 0.0
        for j in range(dim):  # squared distance from q to each child's box
            gap = boxes[left, j] - q[j]
            if gap < 0.0:
                gap = q[j] - boxes[left, dim + j]
            if gap > 0.0:
                bound_left += gap * gap
            gap = boxes[right, j] - q[j]
            if gap < 0.0:
                gap = q[j] - boxes[right, dim + j]
            if gap > 0.0:
                bound_right += gap * gap
        near, far, bound_near, bound_far = left, right, bound_left, bound_right
        if bound_right < bound_left:
            near, far, bound_near, bound_far = right, left, bound_right, bound_left
        if bound_far < bound:  # the far child first: the near one is popped next
            stack_node[top] = far
            stack_bound[top] = bound_far
            top += 1
        if bound_near < bound:
            stack_node[top] = near
            stack_bound[top] = bound_near
            top += 1
    if count > k:
        select(buffer_d, buffer_i, count, k)
    out = np.empty(k, dtype=np.int64)
    for j in range(k):
        out[j] = index[buffer_i[j]]
    return buffer_d[:k].copy(), out


@_njit(cache=True, nogil=True)
def knn_scan(points: Array, points_t: Array, index: IntArray, nodes: IntArray, boxes: Array, q: Array,
             k: int) -> tuple[Array, IntArray]:
    """:func:`knn` by a full scan with a bound from the tree, faster on small sets: (squared distances, indices).

    The bound is the k-th distance among the points of the smallest subtree on q's side
    that holds 2k of them; then all distances are computed in one vectorised pass over
    ``points_t`` (the points transposed, (6, n)), those within the bound are kept without a
    branch per point, and a quickselect picks the k nearest among them.
    """
    node = 0
    while nodes[node, 2] >= 0:  # descend towards q while the nearer child holds 2k points
        left = nodes[node, 2]
        right = nodes[node, 3]
        bound_left = 0.0
        bound_right = 0.0
        for j in range(6):
            gap = boxes[left, j] - q[j]
            if gap < 0.0:
                gap = q[j] - boxes[left, 6 + j]
            if gap > 0.0:
                bound_left += gap * gap
            gap = boxes[right, j] - q[j]
            if gap < 0.0:
                gap = q[j] - boxes[right, 6 + j]
            if gap > 0.0:
                bound_right += gap * gap
        child = left if bound_left <= bound_right else right
        if nodes[child, 1] - nodes[child, 0] < 2 * k:
            break
        node = child
    n = points_t.shape[1]
    d2 = np.empty(n)
    for p in range(n):  # the same sums, in the same order, as in knn, in one pass over the points
        d = 0.0
        for j in range(6):
            diff = points_t[j, p] - q[j]
            d += diff * diff
        d2[p] = d
    start, size = nodes[node, 0], nodes[node, 1] - nodes[node, 0]
    seed_d = np.empty(size)
    seed_i = np.empty(size, dtype=np.int64)
    for p in range(size):
        seed_d[p] = d2[start + p]
        seed_i[p] = p
    bound = select(seed_d, seed_i, size, k) if size > k else np.inf
    kept = np.empty(n + 1, dtype=np.int64)
    count = 0
    for p in range(n):  # at least the seed's k nearest are kept
        kept[count] = p
        count += d2[p] <= bound
    kept_d = np.empty(count)
    for j in range(count):
        kept_d[j] = d2[kept[j]]
    if count > 2 * k and bound > 0.0:
        # narrow down before the quickselect: a histogram of d² / bound in 64 bins finds the bin of
        # the k-th distance; the binning is monotonic, so the bins up to it hold the k nearest
        scale = 64.0 / bound
        histogram = np.zeros(65, dtype=np.int64)
        for j in range(count):
            histogram[int(kept_d[j] * scale)] += 1
        top, total = 0, histogram[0]
        while total < k:
            top += 1
            total += histogram[top]
        narrowed = 0
        for j in range(count):
            kept[narrowed] = kept[j]
            kept_d[narrowed] = kept_d[j]
            narrowed += int(kept_d[j] * scale) <= top
        count = narrowed
    if count > k:
        select(kept_d, kept, count, k)
    out = np.empty(k, dtype=np.int64)
    for j in range(k):
        out[j] = index[kept[j]]
    return kept_d[:k].copy(), out


@_njit(cache=True, nogil=True)
def search(points: Array, points_t: Array, index: IntArray, nodes: IntArray, boxes: Array, q: Array,
           k: int) -> tuple[Array, IntArray]:
    """k nearest neighbours of q by :func:`knn_scan` when the tree carries ``points_t``, else by :func:`knn`."""
    if points_t.shape[1] > 0:
        return knn_scan(points, points_t, index, nodes, boxes, q, k)
    return knn(points, index, nodes, boxes, q, k)


@_njit(cache=True, nogil=True)
def neighbourhood(x: Array, inv_scale: Array, k: int, edge: float, points: Array, points_t: Array, index: IntArray,
                  nodes: IntArray, boxes: Array, q: Array, weights: Array, idx: IntArray) -> bool:
    """llr's neighbourhood of the raw query x, written into q (scaled query), weights and idx.

    The query is scaled as ``x * inv_scale``; the weights are ``(1 - d²/h²)³`` with ``h²`` the
    farthest of the k squared distances times ``edge``. Outputs are written in place rather
    than returned: handing a new array back to Python costs more than the search's arithmetic.
    Returns False, writing only q, when q is not finite (the searches need finite distances).
    """
    for j in range(6):
        q[j] = x[j] * inv_scale[j]
        if not np.isfinite(q[j]):
            return False
    d2, found = search(points, points_t, index, nodes, boxes, q, k)
    farthest = d2[0]
    for j in range(1, k):
        if d2[j] > farthest:
            farthest = d2[j]
    inv_h2 = 1.0 / (farthest * edge)
    for j in range(k):
        u = 1.0 - d2[j] * inv_h2
        weights[j] = u * u * u
        idx[j] = found[j]
    return True


@_njit(cache=True, nogil=True)
def blend(weights: Array, idx: IntArray, counts: Array, field: Array, out: Array) -> None:
    """``out`` (6, 6) = mean of the symmetric 6×6 rows ``field[idx]`` (36 wide), weighted ``weights * counts[idx]``.

    Only the upper triangle is summed and mirrored: the same value as summing both halves in
    the same order, and exactly symmetric.
    """
    flat = out.reshape(-1)
    for c in range(36):
        flat[c] = 0.0
    total = 0.0
    for j in range(idx.shape[0]):
        row = idx[j]
        w = weights[j] * counts[row]
        total += w
        for a in range(6):  # the upper triangle; the rows are symmetric, so the lower one is its mirror
            for b in range(a, 6):
                flat[6 * a + b] += w * field[row, 6 * a + b]
    scale = 1.0 / total
    for a in range(6):
        for b in range(a, 6):
            flat[6 * a + b] *= scale
            flat[6 * b + a] = flat[6 * a + b]


@_njit(cache=True, nogil=True)
def affine_fit(weights: Array, idx: IntArray, moment_rows: Array, reg: Array, q: Array, moments: Array,
               prediction: Array, beta: Array) -> bool:
    """llr's ridge-regularised weighted affine fit, as ``LocallyLinearCupModel._solve_affine``.

    Writes the moments (7, 13, without the ridge), the prediction at q (6,) and beta (7, 6).
    The system ``[Φᵀ w Φ + R] beta = Φᵀ w Y + R'`` is solved by Cholesky on its upper triangle
    (as LAPACK's ``dposv``). Returns False, leaving prediction and beta undefined, when it is
    not positive definite; the caller then takes the numpy path's minimum-norm solution.
    """
    flat = moments.reshape(-1)
    for c in range(91):
        flat[c] = 0.0
    for j in range(idx.shape[0]):
        w = weights[j]
        row = idx[j]
        for c in range(91):
            flat[c] += w * moment_rows[row, c]
    system = moments + reg
    upper = np.zeros((7, 7))
    for j in range(7):  # system[:, :7] = Uᵀ U
        s = system[j, j]
        for m in range(j):
            s -= upper[m, j] * upper[m, j]
        if not s > 0.0:
            return False
        diagonal = np.sqrt(s)
        upper[j, j] = diagonal
        for i in range(j + 1, 7):
            t = system[j, i]
            for m in range(j):
                t -= upper[m, j] * upper[m, i]
            upper[j, i] = t / diagonal
    for c in range(6):  # Uᵀ y = b, then U beta = y, per right-hand side
        for i in range(7):
            t = system[i, 7 + c]
            for m in range(i):
                t -= upper[m, i] * beta[m, c]
            beta[i, c] = t / upper[i, i]
        for i in range(6, -1, -1):
            t = beta[i, c]
            for m in range(i + 1, 7):
                t -= upper[i, m] * beta[m, c]
            beta[i, c] = t / upper[i, i]
        t = beta[0, c]
        for i in range(6):
            t += q[i] * beta[1 + i, c]
        prediction[c] = t
    return True


@_njit(cache=True, nogil=True)
def stiffness_query(x: Array, inv_scale: Array, k: int, edge: float, points: Array, points_t: Array,
                    index: IntArray, nodes: IntArray, boxes: Array, counts: Array, field: Array, q: Array,
                    weights: Array, idx: IntArray, out: Array) -> bool:
    """llr's blended stiffness at the raw x in one call: the neighbourhood into q, weights, idx; K into out.

    Returns False, leaving out undefined, when x is not finite.
    """
    if not neighbourhood(x, inv_scale, k, edge, points, points_t, index, nodes, boxes, q, weights, idx):
        return False
    blend(weights, idx, counts, field, out)
    return True


@_njit(cache=True, nogil=True)
def affine_query(x: Array, inv_scale: Array, k: int, edge: float, points: Array, points_t: Array,
                 index: IntArray, nodes: IntArray, boxes: Array, moment_rows: Array, reg: Array, q: Array,
                 weights: Array, idx: IntArray, moments: Array, beta: Array, prediction: Array) -> bool:
    """llr's affine fit at the raw x in one call, the prediction into ``prediction``; see :func:`affine_fit`.

    Returns False when x is not finite or the system is not positive definite.
    """
    if not neighbourhood(x, inv_scale, k, edge, points, points_t, index, nodes, boxes, q, weights, idx):
        return False
    return affine_fit(weights, idx, moment_rows, reg, q, moments, prediction, beta)
