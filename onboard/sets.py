"""Gains and sets of the tube MPC: K, P (25), the RPI set ε (23), X̂ = X ⊖ ε (24), Δ_z, κ ε.

Gains
-----
K is the LQ gain for (A, B, Q, R) with the sign convention u = K x, so A + BK is Schur.
P solves the Lyapunov equation (25), (A+BK)^T P (A+BK) - P = -(Q + K^T R K); for the LQ gain
it equals the solution of the Riccati equation (a test checks this).

The RPI set ε (Rakovic, Kerrigan, Kouramas, Mayne 2005, ref. [21])
------------------------------------------------------------------
With A_K = A + BK and the disturbance box W, Algorithm 1 of [21] increases s until
α°(s) = min{α : A_K^s W ⊆ α W} satisfies α°(s) <= p / (p + M(s)), where p is the chosen
precision (``MpcParams.rpi_precision_m``) and M(s) = max_j Σ_{i<s} h_W((A_K^i)^T e_j). Then

    F(α, s) = (1 - α)^{-1} ⊕_{i=0}^{s-1} A_K^i W

is RPI and, by Theorem 3 of [21], F_∞ ⊆ F(α, s) ⊆ F_∞ ⊕ B_∞(p) (F_∞ is the minimal RPI set).
F(α, s) is a zonotope (W is a box), so its support function is exact and closed-form:
h_F(d) = (1-α)^{-1} Σ_{i<s} Σ_k r_k |(A_K^{iT} d)_k|.

Representation and how conservative it is
-----------------------------------------
A, B, Q, R (diagonal) and W (a box) do not couple the north and east axes, so A_K^i is block
diagonal and F(α, s) is the Cartesian product of two planar zonotopes, one per axis; ε is
represented per axis and the MPC's rows are the stacked rows of the two axes. Two choices
(``MpcParams.rpi_facets_per_axis``):

* ``0`` - exact: a planar zonotope with m generators has exactly 2m facets, with normals
  orthogonal to its generators, so the H-representation *is* F(α, s): no conservatism beyond
  that of F(α, s) itself (a test compares its LP support with the closed form in random
  directions: equal to ~1e-15). Cost: 4s rows per axis, 132 for the defaults (s = 33).
* ``m >= 8`` (default 48) - an RPI polygon with m prescribed normals per axis (uniform in angle
  after scaling by F(α, s)'s half-widths), offsets from F(α, s)'s exact support and then
  tightened to the smallest RPI polygon with those normals (``rpi_polygon``). A support-
  function outer bound in a finite set of directions is in general *not* RPI; this
  construction is RPI by construction and is checked by sampling in the tests.
  Conservatism measured against the exact F(α, s) (support ratio over 3601 directions): m = 48
  is 1.4 % to 3.8 % larger (it contains F(α, s)), m = 32 up to 7.1 %, m = 64 up to 2.0 %.
  Half-widths for m = 48: 0.4261 m and 0.0975 m/s (exact: 0.4147 m, 0.0958 m/s).
  It is the default because the MPC's solve time is roughly linear in the rows: with the
  paper's settings the whole MPC step takes a median 0.47 ms with m = 48 and 0.86 ms exact.

Either way the conservatism of F(α, s) against F_∞ is bounded by p in every coordinate by
Theorem 3 and, for the paper's numbers, much smaller in practice: with p = 0.02 m, s = 33,
α = 0.0415, the position half-width is 0.4147 m against 0.4135 m for s = 95, α = 2.3e-4
(p = 1e-4), i.e. 1.2 mm (0.3 %) larger; velocity 0.0958 m/s against 0.0955 m/s. Blocks of
dimension > 2 (a model that couples the axes) are refused by both representations.

The other sets are exact H-representations too: X̂ = X ⊖ ε = {x : H_X x <= h_X - h_ε(H_X)}
(exact Pontryagin difference of an H-polytope by a set known by its support function),
Δ_z = C^2(r_z) and the terminal set κ ε = {x : H_ε x <= κ h_ε}.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from onboard.mpc_params import MpcParams
from onboard.nominal_model import (
    AXIS_BLOCKS,
    POSITION_INDICES,
    STATE_DIM,
    NominalModel,
    axis_input_matrix,
    axis_state_matrix,
)


# ---------------------------------------------------------------------------------------------
# Gains
# ---------------------------------------------------------------------------------------------
def lq_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Infinite-horizon discrete LQ gain with u = K x (A + BK Schur)."""
    p = scipy.linalg.solve_discrete_are(a, b, q, r)
    return -np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)


def lyapunov_terminal_weight(
    a_cl: np.ndarray, q: np.ndarray, k: np.ndarray, r: np.ndarray
) -> np.ndarray:
    """P of (25): (A+BK)^T P (A+BK) - P = -(Q + K^T R K)."""
    if np.max(np.abs(np.linalg.eigvals(a_cl))) >= 1.0:
        raise ValueError("A + BK is not Schur stable; (25) has no positive definite solution")
    p = scipy.linalg.solve_discrete_lyapunov(a_cl.T, q + k.T @ r @ k)
    return 0.5 * (p + p.T)


# ---------------------------------------------------------------------------------------------
# Polytopes in H-representation
# ---------------------------------------------------------------------------------------------
SupportLike = Callable[[np.ndarray], float]


def _support_callable(obj: object) -> SupportLike:
    if hasattr(obj, "support"):
        return obj.support  # type: ignore[no-any-return, attr-defined]
    if callable(obj):
        return obj  # type: ignore[return-value]
    raise TypeError(f"{obj!r} has no support function")


@dataclass(frozen=True)
class Polytope:
    """{x : H x <= h}, H of shape (k, n), h of shape (k,)."""

    H: np.ndarray
    h: np.ndarray

    def __post_init__(self) -> None:
        H = np.atleast_2d(np.asarray(self.H, dtype=float))
        h = np.asarray(self.h, dtype=float).reshape(-1)
        if H.shape[0] != h.shape[0]:
            raise ValueError(f"H has {H.shape[0]} rows but h has {h.shape[0]} entries")
        if not (np.all(np.isfinite(H)) and np.all(np.isfinite(h))):
            raise ValueError("polytope data must be finite")
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "h", h)

    @property
    def dim(self) -> int:
        return int(self.H.shape[1])

    @property
    def n_rows(self) -> int:
        return int(self.H.shape[0])

    @classmethod
    def box(cls, lower: np.ndarray, upper: np.ndarray) -> Polytope:
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        n = lower.size
        eye = np.eye(n)
        return cls(np.vstack([eye, -eye]), np.concatenate([upper, -lower]))

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool | np.ndarray:
        """Membership of one point (n,) -> bool, or of a batch (m, n) -> bool array."""
        x = np.asarray(x, dtype=float)
        inside = np.all(x @ self.H.T <= self.h + tol, axis=-1)
        return bool(inside) if x.ndim == 1 else inside

    def support(self, direction: np.ndarray) -> float:
        """h(d) = max {d^T x : H x <= h} by linear programming (HiGHS)."""
        d = np.asarray(direction, dtype=float)
        res = scipy.optimize.linprog(
            -d, A_ub=self.H, b_ub=self.h, bounds=[(None, None)] * self.dim, method="highs"
        )
        if res.status == 3:
            return float("inf")
        if res.status != 0:
            raise ValueError(f"support LP failed: {res.message}")
        return float(-res.fun)

    def scaled(self, factor: float) -> Polytope:
        """factor * P (factor > 0), for a polytope that contains the origin."""
        if not factor > 0:
            raise ValueError(f"scale factor = {factor!r} is out of range (0, inf)")
        return Polytope(self.H, factor * self.h)

    def pontryagin_difference(self, other: object) -> Polytope:
        """self ⊖ other = {x : x + e ∈ self for all e ∈ other} = {x : H x <= h - h_other(H_i)}.

        Exact for an H-polytope self and any compact ``other`` given by its support function
        (an object with ``support(d)`` or a callable)."""
        support = _support_callable(other)
        shrink = np.array([support(row) for row in self.H])
        return Polytope(self.H, self.h - shrink)

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        eye = np.eye(self.dim)
        upper = np.array([self.support(e) for e in eye])
        lower = -np.array([self.support(-e) for e in eye])
        return lower, upper

# ---------------------------------------------------------------------------------------------
# Zonotopes
# ---------------------------------------------------------------------------------------------
def _coordinate_blocks(generators: np.ndarray) -> list[list[int]]:
    """Coordinates that some generator couples, as connected components (union-find)."""
    n = generators.shape[0]
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for col in generators.T:
        nz = np.flatnonzero(col)
        for j in nz[1:]:
            ri, rj = find(int(nz[0])), find(int(j))
            if ri != rj:
                parent[rj] = ri
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values())


def _planar_zonotope_facets(generators: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact facets of the centred planar zonotope G [-1,1]^m: normals ⟂ each generator."""
    g = generators[:, np.linalg.norm(generators, axis=0) > 0.0]
    if g.shape[1] == 0:
        raise ValueError("a zonotope block without generators is not full-dimensional")
    if np.linalg.matrix_rank(g) < 2:
        raise ValueError("a planar zonotope block with parallel generators only is flat")
    normals = np.vstack([-g[1], g[0]]).T
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    # One representative per direction (parallel generators give the same facet pair).
    angle = np.mod(np.arctan2(normals[:, 1], normals[:, 0]), np.pi)
    order = np.argsort(angle)
    keep = [order[0]]
    for idx in order[1:]:
        if abs(angle[idx] - angle[keep[-1]]) > 1e-12:
            keep.append(idx)
    normals = normals[keep]
    offsets = np.abs(normals @ g).sum(axis=1)
    return np.vstack([normals, -normals]), np.concatenate([offsets, offsets])


def _planar_zonotope_vertices(center: np.ndarray, generators: np.ndarray) -> np.ndarray:
    """Vertices of c + G [-1,1]^m in the plane, counter-clockwise."""
    g = generators[:, np.linalg.norm(generators, axis=0) > 0.0].copy()
    # Orient every generator into the upper half plane, sort by angle.
    flip = (g[1] < 0) | ((g[1] == 0) & (g[0] < 0))
    g[:, flip] *= -1.0
    g = g[:, np.argsort(np.arctan2(g[1], g[0]))]
    start = center - g.sum(axis=1)
    steps = np.hstack([np.zeros((2, 1)), 2.0 * g[:, :-1]])
    first = start[:, None] + np.cumsum(steps, axis=1)  # m vertices of one half of the boundary
    return np.hstack([first, 2.0 * center[:, None] - first]).T


@dataclass(frozen=True)
class Zonotope:
    """c + G [-1, 1]^m; G of shape (n, m)."""

    center: np.ndarray
    generators: np.ndarray

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=float).reshape(-1)
        g = np.asarray(self.generators, dtype=float).reshape(c.size, -1)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "generators", g)

    @property
    def dim(self) -> int:
        return int(self.center.size)

    @classmethod
    def box(cls, half_width: np.ndarray) -> Zonotope:
        r = np.asarray(half_width, dtype=float)
        return cls(np.zeros(r.size), np.diag(r))

    def support(self, direction: np.ndarray) -> float:
        d = np.asarray(direction, dtype=float)
        return float(d @ self.center + np.abs(self.generators.T @ d).sum())

    def scaled(self, factor: float) -> Zonotope:
        return Zonotope(factor * self.center, factor * self.generators)

    def blocks(self) -> list[list[int]]:
        """Coordinate blocks that no generator couples; the zonotope is their product."""
        return _coordinate_blocks(self.generators)

    def to_polytope(self) -> Polytope:
        """Exact H-representation, for zonotopes whose coordinate blocks have dimension <= 2."""
        rows: list[np.ndarray] = []
        rhs: list[np.ndarray] = []
        for block in self.blocks():
            cols = np.flatnonzero(np.any(self.generators[block] != 0.0, axis=0))
            g = self.generators[np.ix_(block, cols)]
            c = self.center[block]
            if len(block) == 1:
                half = np.abs(g).sum()
                normals, offsets = np.array([[1.0], [-1.0]]), np.array([half, half])
            elif len(block) == 2:
                normals, offsets = _planar_zonotope_facets(g)
            else:
                raise ValueError(
                    f"exact H-representation needs coordinate blocks of dimension <= 2; "
                    f"coordinates {block} are coupled"
                )
            full = np.zeros((normals.shape[0], self.dim))
            full[:, block] = normals
            rows.append(full)
            rhs.append(offsets + normals @ c)
        return Polytope(np.vstack(rows), np.concatenate(rhs))

    def block_vertices(self) -> list[tuple[list[int], np.ndarray]]:
        """Vertices of each planar (or 1-D) block; the zonotope's vertices are their products."""
        out = []
        for block in self.blocks():
            g = self.generators[block]
            c = self.center[block]
            if len(block) == 1:
                half = np.abs(g).sum()
                out.append((block, np.array([[c[0] - half], [c[0] + half]])))
            elif len(block) == 2:
                out.append((block, _planar_zonotope_vertices(c, g)))
            else:
                raise ValueError(f"vertices need blocks of dimension <= 2; got {block}")
        return out


# ---------------------------------------------------------------------------------------------
# RPI outer approximation of the minimal RPI set (Rakovic et al. 2005)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SetBlock:
    """One coordinate block of a product set: its coordinates and its vertices (k, len)."""

    coordinates: tuple[int, ...]
    vertices: np.ndarray


@dataclass(frozen=True)
class RpiSet:
    """ε for x+ = A_K x + w, w ∈ W = box(w_half_width), as used by the MPC.

    ``zonotope`` is F(α, s) of [21]; ``polytope`` is ε in H-representation, either exactly
    F(α, s) (``representation == "exact"``) or the RPI polygon per axis that contains it
    (``"polygon-<m>"``, see ``rpi_polygon``). ``blocks`` are ε's coordinate blocks with their
    vertices; ``support`` and ``position_extent_m`` are exact through them.
    ``m_s`` is M(s) of [21]; ``precision_m`` the p that Algorithm 1 was run with."""

    a_cl: np.ndarray
    w_half_width: np.ndarray
    alpha: float
    s: int
    m_s: float
    precision_m: float
    zonotope: Zonotope
    polytope: Polytope
    blocks: tuple[SetBlock, ...]
    representation: str

    def support(self, direction: np.ndarray) -> float:
        """Exact support function of ε (a product of blocks: the sum of the blocks' supports)."""
        d = np.asarray(direction, dtype=float)
        return float(sum(np.max(b.vertices @ d[list(b.coordinates)]) for b in self.blocks))

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool | np.ndarray:
        return self.polytope.contains(x, tol)

    def half_widths(self) -> np.ndarray:
        """Half-widths of the bounding box, per state (the set is centrally symmetric)."""
        out = np.zeros(self.zonotope.dim)
        for b in self.blocks:
            out[list(b.coordinates)] = np.max(np.abs(b.vertices), axis=0)
        return out


def _rakovic_alpha(power: np.ndarray, r: np.ndarray) -> float:
    """α°(s) = max_i h_W((A^s)^T f_i) / g_i for the box W = {|w_k| <= r_k}."""
    return float(np.max((np.abs(power) @ r) / r))


def _polygon_vertices(normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Vertices of {x : n_k . x <= h_k} for normals sorted by angle, every line supporting."""
    nxt = np.roll(np.arange(normals.shape[0]), -1)
    a = np.stack([normals, normals[nxt]], axis=1)  # (m, 2, 2)
    rhs = np.stack([offsets, offsets[nxt]], axis=1)
    return np.linalg.solve(a, rhs[..., None])[..., 0]


def rpi_polygon(
    a_block: np.ndarray,
    w_block: np.ndarray,
    f_block: Zonotope,
    facets: int,
    *,
    max_iter: int = 5000,
) -> tuple[np.ndarray, np.ndarray]:
    """An RPI polygon with ``facets`` prescribed normals that contains F_∞, for one axis.

    Normals: ``facets`` directions uniform in angle in coordinates scaled by the half-widths of
    F(α, s). Offsets: start from β h_F (the support of F(α, s), scaled by the smallest β >= 1
    that makes the polygon RPI: β >= h_W(d_k) / (h_F(d_k) - h_P(A^T d_k))), then iterate
    h <- h_W(D) + h_P(h)(A^T D). The map is monotone and the start is RPI (T(h) <= h), so every
    iterate is RPI and they decrease to the smallest RPI polygon with these normals above the
    start. Every RPI set contains the minimal one, so the result contains F_∞; it need not
    contain F(α, s), but for the paper's numbers and m = 48 it does, with a margin of 1.4 % to
    3.8 % in support (tested). Returns (normals (m, 2), offsets (m,))."""
    hw = np.abs(f_block.generators).sum(axis=1)
    theta = 2.0 * np.pi * np.arange(facets) / facets
    normals = np.column_stack([np.cos(theta) / hw[0], np.sin(theta) / hw[1]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    mapped = normals @ a_block  # rows (A^T d_k)^T
    h_w = np.abs(normals) @ w_block

    def image_support(h: np.ndarray) -> np.ndarray:
        return np.max(_polygon_vertices(normals, h) @ mapped.T, axis=0)

    h = np.abs(normals @ f_block.generators).sum(axis=1)
    gap = h - image_support(h)
    if np.any(gap <= 0.0):
        raise ValueError(f"{facets} facets per axis are too few for a contractive polygon")
    h = max(1.0, float(np.max(h_w / gap))) * h
    for _ in range(max_iter):
        h_next = np.minimum(h_w + image_support(h), h)
        done = np.max(h - h_next) <= 1e-13 * np.max(h)
        h = h_next
        if done:
            break
    # Guard against rounding: enforce T(h) <= h exactly as computed.
    h = np.maximum(h, h_w + image_support(h))
    return normals, h


def rpi_outer_approximation(
    a_cl: np.ndarray,
    w_half_width: np.ndarray,
    precision_m: float,
    *,
    facets_per_block: int = 0,
    s_max: int = 2000,
) -> RpiSet:
    """Algorithm 1 of Rakovic et al. 2005 for a box W centred at the origin, then ε.

    ``facets_per_block = 0``: ε = F(α, s) exactly; otherwise ε is the RPI polygon of
    ``rpi_polygon`` per 2-D block (fewer rows, slightly larger)."""
    a_cl = np.asarray(a_cl, dtype=float)
    r = np.asarray(w_half_width, dtype=float)
    if np.any(r <= 0.0):
        raise ValueError(f"w_half_width = {r!r} must be positive")
    if not precision_m > 0:
        raise ValueError(f"precision_m = {precision_m!r} is out of range (0, inf)")
    n = a_cl.shape[0]
    power = np.eye(n)  # A_K^{s}
    powers = []  # A_K^0 .. A_K^{s-1}
    sums = np.zeros(n)  # Σ_{i<s} h_W((A_K^i)^T e_j) per j (W symmetric: same for -e_j)
    for s in range(1, s_max + 1):  # noqa: B007 - s is Algorithm 1's result
        powers.append(power)
        sums = sums + np.abs(power) @ r
        power = a_cl @ power
        alpha = _rakovic_alpha(power, r)
        m_s = float(np.max(sums))
        if alpha <= precision_m / (precision_m + m_s):
            break
    else:
        raise ValueError(f"Algorithm 1 of Rakovic et al. did not terminate within s_max = {s_max}")
    zono = Zonotope(np.zeros(n), np.hstack([p * r for p in powers]) / (1.0 - alpha))
    blocks: list[SetBlock] = []
    if facets_per_block == 0:
        polytope = zono.to_polytope()
        for coords, verts in zono.block_vertices():
            blocks.append(SetBlock(tuple(coords), verts))
        representation = "exact"
    else:
        rows, rhs = [], []
        for coords in zono.blocks():
            if len(coords) != 2:
                raise ValueError(f"polygon representation needs 2-D blocks; got {coords}")
            others = [i for i in range(n) if i not in coords]
            if np.any(a_cl[np.ix_(coords, others)] != 0.0):
                raise ValueError(f"A + BK couples coordinates {coords} to others")
            cols = np.flatnonzero(np.any(zono.generators[coords] != 0.0, axis=0))
            f_block = Zonotope(np.zeros(2), zono.generators[np.ix_(coords, cols)])
            normals, h = rpi_polygon(
                a_cl[np.ix_(coords, coords)], r[coords], f_block, facets_per_block
            )
            full = np.zeros((normals.shape[0], n))
            full[:, coords] = normals
            rows.append(full)
            rhs.append(h)
            blocks.append(SetBlock(tuple(coords), _polygon_vertices(normals, h)))
        polytope = Polytope(np.vstack(rows), np.concatenate(rhs))
        representation = f"polygon-{facets_per_block}"
    return RpiSet(
        a_cl=a_cl,
        w_half_width=r,
        alpha=alpha,
        s=s,
        m_s=m_s,
        precision_m=float(precision_m),
        zonotope=zono,
        polytope=polytope,
        blocks=tuple(blocks),
        representation=representation,
    )


def position_extent_m(e: RpiSet) -> float:
    """max_{e ∈ E} ||C e||_2 = max over unit planar directions d of h_E(C^T d), in metres.

    The largest planar distance between the actual and the nominal position that the tube
    allows; exact (the maximum of a convex function over a polytope is at a vertex, and the
    vertices of a product are the products of the blocks' vertices). For the paper's numbers
    it is 0.6026 m with the default polygon ε (0.5865 m with the exact F(α, s)): the per-axis
    position half-width is 0.4261 m (0.4147 m) and the projection of ε on the plane is the
    square of that half-width, whose corner is at √2 times it. A ground station that wants
    the per-axis figure uses ``e.half_widths()``."""
    points = np.zeros((1, 2))
    for block in e.blocks:
        proj = np.zeros((block.vertices.shape[0], 2))
        for k, idx in enumerate(POSITION_INDICES):
            if idx in block.coordinates:
                proj[:, k] = block.vertices[:, block.coordinates.index(idx)]
        points = (points[:, None, :] + np.unique(proj, axis=0)[None, :, :]).reshape(-1, 2)
    return float(np.max(np.linalg.norm(points, axis=1)))


# ---------------------------------------------------------------------------------------------
# Everything the MPC needs, from the parameters
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TubeSets:
    """Gains and sets of (21)-(26) for one ``MpcParams``."""

    model: NominalModel
    q: np.ndarray
    r: np.ndarray
    k: np.ndarray  # (2, 4), u = K x
    a_cl: np.ndarray  # A + BK
    p: np.ndarray  # (25)
    w: Polytope  # W
    epsilon: RpiSet  # ε of (23)
    state_box: Polytope  # X
    x_hat: Polytope  # X̂ = X ⊖ ε of (24)
    delta_z: Polytope  # Δ_z of (22d), in the output space
    terminal: Polytope  # κ ε of (22e) (our reading, see onboard.tube_mpc)


def build_tube_sets(params: MpcParams) -> TubeSets:
    """K and P per axis (the axes are decoupled, so K is exactly block diagonal), then ε, X̂."""
    model = NominalModel.from_dt(params.dt_s)
    q = np.diag(params.q_weights)
    r = np.diag(params.r_weights)
    k = np.zeros((2, STATE_DIM))
    for axis, block in enumerate(AXIS_BLOCKS):
        q_axis = q[np.ix_(block, block)]
        r_axis = r[axis : axis + 1, axis : axis + 1]
        k[axis, list(block)] = lq_gain(
            axis_state_matrix(params.dt_s), axis_input_matrix(params.dt_s), q_axis, r_axis
        )[0]
    a_cl = model.a + model.b @ k
    p = lyapunov_terminal_weight(a_cl, q, k, r)
    w_half = np.asarray(params.w_half_width)
    epsilon = rpi_outer_approximation(
        a_cl, w_half, params.rpi_precision_m, facets_per_block=params.rpi_facets_per_axis
    )
    state_box = Polytope.box(np.asarray(params.state_lower), np.asarray(params.state_upper))
    x_hat = state_box.pontryagin_difference(epsilon)
    if np.any(x_hat.h[:STATE_DIM] + x_hat.h[STATE_DIM:] <= 0.0):
        widths = np.asarray(params.state_upper) - np.asarray(params.state_lower)
        raise ValueError(
            f"X ⊖ ε is empty: the state box widths {widths.tolist()} do not exceed the widths "
            f"of ε {(2.0 * epsilon.half_widths()).tolist()}"
        )
    dz = np.asarray(params.delta_z_half_width_m)
    return TubeSets(
        model=model,
        q=q,
        r=r,
        k=k,
        a_cl=a_cl,
        p=p,
        w=Polytope.box(-w_half, w_half),
        epsilon=epsilon,
        state_box=state_box,
        x_hat=x_hat,
        delta_z=Polytope.box(-dz, dz),
        terminal=epsilon.polytope.scaled(params.kappa),
    )
