"""The Numba peer: the closed loop of SPEC.md as a skilled Numba user writes it for throughput.

- One compiled driver (`advance`) runs every step; Python is not involved between stages. Each RK4
  stage is one fused `parallel=True` pass: for each agent it gathers the pair sums over its Verlet
  row, evaluates controller (3) and the plant, does the RK4 bookkeeping (the running sum
  k1 + 2 k2 + 2 k3 and the next stage's state y + c dt k) and computes the next stage's T and T', so
  every stage reads and writes each agent's data once.
- Each agent's data is one row: its state y = (x, v, mass_hat, damping_hat, beta_hat, delta), the
  stage's state, the running RK4 sum, T_ref (its T at the last list build), w i and the latest
  disturbance. T and T' of a stage are a second row per agent, (T, T'), which is all a neighbour's
  pair term reads: one pair costs one short contiguous read.
- The prange loop runs over chunks of CHUNK agents. A chunk reads the frame's matrices and the
  gains into local scalars once (the 2 x 2 / 3 x 3 algebra is written out on them) and writes its
  own partial results (nearest pair, bounding boxes, all finite) to its row of `stats`, which the
  driver combines: no reduction variables, no atomics. Each agent sums over its own row in a fixed
  order, so results do not depend on the thread count.
- Every helper is inlined at Numba-IR level (`inline="always"`): a plain call between compiled
  functions increfs and decrefs its array arguments (atomic operations on counters that both
  threads share) and LLVM does not inline across Numba's functions.
- A Verlet list with skin: every pair closer than R + skin in T-space when it was built, from a
  cell grid. It is rebuilt when regiontrack's bound (rust/src/neighbours.rs) no longer guarantees
  that it holds every pair within R: with e_i = T_i - M T_ref,i the list is kept while
      R + skin - diag(box of the e_i) >= R   for M = I, or
      (R + skin) / (1 + |A_ref A^-1 - I|_F) - diag(box of the e_i) >= R   for M = A A_ref^-1.
  The same bounds give every pair |T_i - T_j| >= max(d_ij - diag_I, shrink d_ij - diag_M) from its
  distance d_ij at the build, so rows sorted by d_ij end their scan at the first d_ij that cannot be
  in range.
- At each rebuild the agents are renumbered into cell order (neighbours sit close in memory); the
  caller's order is kept in `order` and every result is given back in it.
- The disturbance a sin(w i t) is computed once for the two mid stages, and once for the last stage
  and the next step's first (both at t_k+1).
- The workqueue threading layer starts a parallel loop much faster than the OpenMP layer on a
  loaded machine, where a stage is short.

IEEE arithmetic throughout (no fastmath: the results must agree with regiontrack's and
tests/reference.py's to rounding). Scalar gains and one Ball region, as `common.parameters` reads
them; 2-D and 3-D (the kernels are compiled for each dimension, with 3-vectors as tuples whose z
part only exists in 3-D: R(phi) turns about z and S is diagonal, so every matrix of the frame is a
2 x 2 block and a z entry).
"""
from __future__ import annotations

import functools
import math
import os

import numba
import numpy as np
from numba import njit, prange

from . import common
from .common import A_ACCEL, A_INV, A_RATE, ORIGIN, ORIGIN_RATE, A, B, matmul
from .common import frame as frame_at

if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"

#: Agents per parallel task.
CHUNK = 64
#: Candidate pairs a chunk handles at a time.
EDGE_BLOCK = 256
#: Skin of the Verlet list as a fraction of the sensing range (regiontrack's SKIN_FRACTION).
SKIN_FRACTION = 0.3
#: Slack on the list's bounds: far above the rounding of T (|T| <~ 1e4), far below the skin.
MARGIN = 1e-6

# The closed loop's scalars, a float array indexed by these (CENTER_*: the Ball's center; QUADRATIC
# 1.0 for the quadratic region potential, 0.0 for ln cosh).
(QUADRATIC, CENTER_X, CENTER_Y, CENTER_Z, RADIUS2, K_G, K_P, RANGE2, MIN2, PAIR_COEF, CUTOFF, K_S, K_THETA,
 K_BETA, K_DELTA, ALPHA, MASS, DAMPING, AMPLITUDE) = range(19)
N_LAW = 19
# Outputs of the check kernel `evaluate_terms`: vectors (12, N, n) and numbers (8, N).
TERM_VECTORS = ("T", "T_dot", "xi", "rho", "zeta", "zeta_dot", "xr_dot", "xr_ddot", "s", "v_robust", "tau", "v_dot")
TERM_NUMBERS = ("mass_hat_dot", "damping_hat_dot", "beta_hat_dot", "delta_dot", "P_G", "pair_energy", "disturbance",
                "nearest_q")
# Status of `advance`.
OK, COLLISION, NON_FINITE = range(3)

LN2 = math.log(2.0)

# fastmath off (IEEE arithmetic, as the other implementations); NumPy's error model: a division by
# zero gives inf as in NumPy and Rust instead of a checked Python ZeroDivisionError.
jit = functools.partial(njit, fastmath=False, error_model="numpy")
parallel_jit = functools.partial(njit, parallel=True, fastmath=False, error_model="numpy")
inline_jit = functools.partial(njit, fastmath=False, error_model="numpy", inline="always")


def layout(dim: int) -> dict[str, int]:
    """Columns of an agent's row for dimension `dim`: the state y = (x, v, mass_hat, damping_hat,
    beta_hat, delta) at Y, the stage's state (y + c dt k) at STAGE, the running RK4 sum
    (k1 + 2 k2 + ...) at SUM, each WIDTH wide; T_ref at REF; w i at FREQUENCY (i the agent's 1-based
    number in the caller's order); a sin(w i t) at the latest stage time that computed it at
    DISTURBANCE; ROW columns in all."""
    width = 2 * dim + 4
    ref = 3 * width
    return dict(WIDTH=width, Y=0, STAGE=width, SUM=2 * width, REF=ref, FREQUENCY=ref + dim,
                DISTURBANCE=ref + dim + 1, ROW=ref + dim + 2)


@functools.cache
def kernels(dim: int):
    """The kernels for dimension `dim`: (transform_pass, evaluate_terms, rebuild, advance, N_STATS).
    Numba compiles them on first call."""
    D = dim  # compile-time constants in every kernel below
    columns = layout(dim)
    STAGE, SUM, REF = columns["STAGE"], columns["SUM"], columns["REF"]
    FREQUENCY, DISTURBANCE = columns["FREQUENCY"], columns["DISTURBANCE"]
    # columns within a state: x, v, then the four numbers
    V = D
    MASS_HAT, DAMPING_HAT, BETA_HAT, DELTA = 2 * D, 2 * D + 1, 2 * D + 2, 2 * D + 3
    ZERO = (0.0, 0.0, 0.0)
    INF = math.inf
    # Per chunk: all finite (1 or 0), nearest q, then the min and max corners of the box of
    # e_i = T_i - T_ref,i and of the box of e_i = T_i - M T_ref,i.
    RIDE, STAY = 2, 2 + 2 * D
    N_STATS = 2 + 4 * D
    # Fields of a chunk's lanes (3 each for a vector, of which 2-D uses 2): the stage's state (WIDTH),
    # zeta, zeta', the disturbance (the inputs of control_law), then v' and the estimates' rates.
    WIDTH = columns["WIDTH"]
    L_STATE = 0
    L_ZETA = 2 * D + 4
    L_ZETA_RATE = L_ZETA + 3
    L_DISTURBANCE = L_ZETA_RATE + 3
    N_LANE_INPUTS = L_DISTURBANCE + 1
    L_V_DOT = N_LANE_INPUTS
    L_MASS_HAT_DOT, L_DAMPING_HAT_DOT, L_BETA_HAT_DOT, L_DELTA_DOT = L_V_DOT + 3, L_V_DOT + 4, L_V_DOT + 5, L_V_DOT + 6
    # ... and the pair sums rho, rho', sum_j U_Rij
    L_RHO = L_V_DOT + 7
    L_RHO_RATE = L_RHO + 3
    L_ENERGY = L_RHO_RATE + 3
    N_LANE_FIELDS = L_ENERGY + 1
    # Fields of a block of candidates (pairs), field f of candidate k at edges[f * EDGE_BLOCK + k]: dT
    # (then g dT), dT' (then J_ij (T_i' - T_j')), q, U_Rij; the candidate's lane in a second array.
    E_OFFSET, E_RATE, E_Q, E_ENERGY = 0, 3, 6, 7
    N_EDGE_FIELDS = 8

    # ---- 3-vectors (x, y, z) whose z is only read and written in 3-D, and block matrices
    # (m00, m01, m10, m11, m22): in 2-D the z lanes are dead code that the compiler drops.
    @inline_jit
    def get(a, i, k):  # columns k .. k + D - 1 of row i
        return (a[i, k], a[i, k + 1], a[i, k + 2] if D == 3 else 0.0)

    @inline_jit
    def put(a, i, k, u):
        a[i, k] = u[0]
        a[i, k + 1] = u[1]
        if D == 3:
            a[i, k + 2] = u[2]

    @inline_jit
    def add(u, w):
        return (u[0] + w[0], u[1] + w[1], u[2] + w[2])

    @inline_jit
    def sub(u, w):
        return (u[0] - w[0], u[1] - w[1], u[2] - w[2])

    @inline_jit
    def mul(c, u):
        return (c * u[0], c * u[1], c * u[2])

    @inline_jit
    def dot(u, w):
        r = u[0] * w[0] + u[1] * w[1]
        if D == 3:
            r += u[2] * w[2]
        return r

    @inline_jit
    def vmin(u, w):
        return (min(u[0], w[0]), min(u[1], w[1]), min(u[2], w[2]))

    @inline_jit
    def vmax(u, w):
        return (max(u[0], w[0]), max(u[1], w[1]), max(u[2], w[2]))

    @inline_jit
    def block(frame, k):
        return (frame[k, 0, 0], frame[k, 0, 1], frame[k, 1, 0], frame[k, 1, 1], frame[k, 2, 2] if D == 3 else 0.0)

    @inline_jit
    def origin_row(origin, k):
        return (origin[k, 0], origin[k, 1], origin[k, 2] if D == 3 else 0.0)

    @inline_jit
    def mv(m, u):  # M u
        return (m[0] * u[0] + m[1] * u[1], m[2] * u[0] + m[3] * u[1], m[4] * u[2])

    @inline_jit
    def mtv(m, u):  # M^T u
        return (m[0] * u[0] + m[2] * u[1], m[1] * u[0] + m[3] * u[1], m[4] * u[2])

    @inline_jit
    def scalars(law):
        """The gains as a tuple of locals (a chunk reads them once)."""
        return (law[0], law[1], law[2], law[3], law[4], law[5], law[6], law[7], law[8], law[9], law[10], law[11],
                law[12], law[13], law[14], law[15], law[16], law[17], law[18])

    # ---- the closed loop, term by term

    @inline_jit
    def region_terms(g, position, position_rate):
        """(xi, H_G T', P_G) of the Ball: f = |T - c|^2 - D^2, grad f = 2 (T - c), Hess f = 2 I; the
        potential acts where f > 0."""
        from_center = sub(position, (g[CENTER_X], g[CENTER_Y], g[CENTER_Z]))
        f = dot(from_center, from_center) - g[RADIUS2]
        xi = ZERO
        hess_rate = ZERO
        region_energy = 0.0
        if f > 0.0:
            grad = mul(2.0, from_center)
            k_g = g[K_G]
            if g[QUADRATIC] != 0.0:  # P = k_g f^2, xi = 2 k_g f grad f, H = 2 k_g (grad f grad f^T + f Hess f)
                force_coef, outer_coef, hess_coef = 2.0 * k_g * f, 2.0 * k_g, 2.0 * k_g * f
                region_energy = k_g * f * f
            else:  # P = k_g ln cosh f, xi = k_g tanh f grad f, H = k_g (sech^2 f grad f grad f^T + tanh f Hess f)
                th = math.tanh(f)
                force_coef, outer_coef, hess_coef = k_g * th, k_g * (1.0 - th * th), k_g * th
                region_energy = k_g * (f + math.log1p(math.exp(-2.0 * f)) - LN2)
            xi = mul(force_coef, grad)
            hess_rate = add(mul(outer_coef * dot(grad, position_rate), grad), mul(2.0 * hess_coef, position_rate))
        return xi, hess_rate, region_energy

    @inline_jit
    def control_law(g, a, a_rate, a_accel, a_inv, b, origin, origin_rate, x, v, mass_hat, damping_hat, beta_hat,
                    delta, zeta, zeta_rate, disturbance):
        """Controller (3) and the plant for one agent, given zeta = alpha xi + rho and zeta'. Returns
        (xr', xr'', s, v_robust, tau, v', mass_hat', damping_hat', beta_hat', delta'). No branches
        and no calls (sqrt is an instruction): a loop of it over a chunk's lanes vectorizes."""
        dx = sub(x, origin)
        dx_rate = sub(v, origin_rate)
        w = add(mv(a_rate, dx), zeta)                                       # A' dx + zeta
        w_rate = add(add(mv(a_accel, dx), mv(a_rate, dx_rate)), zeta_rate)  # A'' dx + A' dx' + zeta'
        xr_dot = sub(origin_rate, mv(a_inv, w))                             # x_o' - A^-1 w
        xr_ddot = sub(mv(b, w), mv(a_inv, w_rate))                          # A^-1 A' A^-1 w - A^-1 w'
        s = sub(v, xr_dot)
        s_norm = math.sqrt(dot(s, s))
        denominator = beta_hat * s_norm + delta
        robust_coef = -beta_hat * beta_hat / denominator
        robust = mul(robust_coef if denominator != 0.0 else 0.0, s)
        # tau = -k_s s - A^T zeta + Y theta_hat + v_robust with Y = [xr'', xr'], theta_hat = [M_hat, eta_hat]
        tau = add(add(sub(mul(-g[K_S], s), mtv(a, zeta)), add(mul(mass_hat, xr_ddot), mul(damping_hat, xr_dot))),
                  robust)
        # M v' = tau - eta v - tau_d, tau_d = a sin(w i t) (1, 1[, 1])
        mass, damping = g[MASS], g[DAMPING]
        v_dot = ((tau[0] - damping * v[0] - disturbance) / mass,
                 (tau[1] - damping * v[1] - disturbance) / mass,
                 (tau[2] - damping * v[2] - disturbance) / mass)
        k_theta = g[K_THETA]
        return (xr_dot, xr_ddot, s, robust, tau, v_dot,
                -k_theta * dot(xr_ddot, s), -k_theta * dot(xr_dot, s),  # theta_hat' = -k_theta Y^T s
                g[K_BETA] * s_norm, -g[K_DELTA] * delta)

    # ---- RK4 bookkeeping of one state part at stage 1..4: stages 1-3 update the running sum
    # (k1, k1 + 2 k2, k1 + 2 k2 + 2 k3) and return the next stage's state y + (dt/2, dt/2, dt) k;
    # stage 4 returns y + dt/6 (k1 + 2 k2 + 2 k3 + k4). Both write what they return.

    @inline_jit
    def rk4_vector(stage, dt, rows, i, part, rate):
        y = get(rows, i, part)
        if stage == 4:
            y = add(y, mul(dt / 6.0, add(get(rows, i, SUM + part), rate)))
            put(rows, i, part, y)
            return y
        put(rows, i, SUM + part, rate if stage == 1 else add(get(rows, i, SUM + part), mul(2.0, rate)))
        following = add(y, mul(0.5 * dt if stage < 3 else dt, rate))
        put(rows, i, STAGE + part, following)
        return following

    @inline_jit
    def rk4_number(stage, dt, rows, i, part, rate):
        y = rows[i, part]
        if stage == 4:
            rows[i, part] = y + dt / 6.0 * (rows[i, SUM + part] + rate)
            return
        rows[i, SUM + part] = rate if stage == 1 else rows[i, SUM + part] + 2.0 * rate
        rows[i, STAGE + part] = y + (0.5 * dt if stage < 3 else dt) * rate

    # ---- a chunk's lanes: field f of lane l at lanes[f * CHUNK + l], so that a loop over the lanes
    # reads and writes contiguous memory at distances the compiler can see (it vectorizes such a loop)

    @inline_jit
    def lane(lanes, f, ln):
        return (lanes[f * CHUNK + ln], lanes[(f + 1) * CHUNK + ln], lanes[(f + 2) * CHUNK + ln] if D == 3 else 0.0)

    @inline_jit
    def set_lane(lanes, f, ln, u):
        lanes[f * CHUNK + ln] = u[0]
        lanes[(f + 1) * CHUNK + ln] = u[1]
        if D == 3:
            lanes[(f + 2) * CHUNK + ln] = u[2]

    # ---- the pair terms of a chunk

    @inline_jit
    def edge_vector(edges, f, k):
        return (edges[f * EDGE_BLOCK + k], edges[(f + 1) * EDGE_BLOCK + k],
                edges[(f + 2) * EDGE_BLOCK + k] if D == 3 else 0.0)

    @inline_jit
    def set_edge_vector(edges, f, k, u):
        edges[f * EDGE_BLOCK + k] = u[0]
        edges[(f + 1) * EDGE_BLOCK + k] = u[1]
        if D == 3:
            edges[(f + 2) * EDGE_BLOCK + k] = u[2]

    @inline_jit
    def pair_differences(i, ln, e, end, tt, neighbours, distances, d_max, edges, edge_lanes, k):
        """Gathers agent i's candidates e .. end - 1 (pairs i, j = neighbours[e]) whose build distance is
        below d_max into the block from index k on: dT = T_i - T_j, dT' = T_i' - T_j', and the lane ln
        of i. Rows ascend in build distance, so the scan ends at the first candidate that cannot be in
        range, or when the block is full. Returns (the next candidate, the next index in the block, the
        row is done)."""
        position = get(tt, i, 0)
        position_rate = get(tt, i, D)
        while e < end and k < EDGE_BLOCK:
            if distances[e] >= d_max:
                return e, k, True
            j = neighbours[e]
            set_edge_vector(edges, E_OFFSET, k, sub(position, get(tt, j, 0)))
            set_edge_vector(edges, E_RATE, k, sub(position_rate, get(tt, j, D)))
            edge_lanes[k] = ln
            e += 1
            k += 1
        return e, k, e == end

    @inline_jit
    def pair_terms(n_edges, g, edges):
        """In place, for each candidate with q = |dT|^2 < R^2: (dT, dT') becomes
        (g(q) dT, J_ij (T_i' - T_j')) = (g dT, g dT' + 2 g'(q) (dT . dT') dT), with its q and U_Rij, where
            g  = 4 k_p (R^2 - r^2) (q - R^2) / (q - r^2)^3,
            g' = 4 k_p (R^2 - r^2) [1 / (q - r^2)^3 - 3 (q - R^2) / (q - r^2)^4],
            U  = k_p (q - R^2)^2 / (q - r^2)^2;
        every other candidate gets zeros and q = inf. One loop without branches or calls over fields at
        fixed distances in one array: the compiler vectorizes it (4 candidates per instruction with AVX2)."""
        range2, min2, pair_coef, k_p = g[RANGE2], g[MIN2], g[PAIR_COEF], g[K_P]
        for k in range(n_edges):
            offset = edge_vector(edges, E_OFFSET, k)
            relative_rate = edge_vector(edges, E_RATE, k)
            q = dot(offset, offset)
            inside = q < range2
            m = q - range2
            inv_d = 1.0 / (q - min2)
            inv_d3 = inv_d * inv_d * inv_d
            gq = pair_coef * m * inv_d3 if inside else 0.0
            g_prime = pair_coef * (inv_d3 - 3.0 * m * inv_d3 * inv_d)
            h = 2.0 * g_prime * dot(offset, relative_rate) if inside else 0.0
            # (written out: a loop over the components here would be the loop the compiler vectorizes)
            set_edge_vector(edges, E_OFFSET, k, mul(gq, offset))
            set_edge_vector(edges, E_RATE, k, add(mul(gq, relative_rate), mul(h, offset)))
            edges[E_Q * EDGE_BLOCK + k] = q if inside else INF
            edges[E_ENERGY * EDGE_BLOCK + k] = k_p * m * m * inv_d * inv_d if inside else 0.0

    @inline_jit
    def pair_sums(n_edges, edges, edge_lanes, lanes):
        """Adds the terms of the block's candidates 0 .. n_edges - 1 to their agents' lanes (L_RHO,
        L_RHO_RATE, L_ENERGY of lane edge_lanes[k]), in the rows' order; returns the nearest q."""
        q_min = INF
        ln = edge_lanes[0]
        rho = lane(lanes, L_RHO, ln)
        rho_rate = lane(lanes, L_RHO_RATE, ln)
        energy = lanes[L_ENERGY * CHUNK + ln]
        for k in range(n_edges):
            now = edge_lanes[k]
            if now != ln:  # the next agent's row
                set_lane(lanes, L_RHO, ln, rho)
                set_lane(lanes, L_RHO_RATE, ln, rho_rate)
                lanes[L_ENERGY * CHUNK + ln] = energy
                ln = now
                rho = lane(lanes, L_RHO, ln)
                rho_rate = lane(lanes, L_RHO_RATE, ln)
                energy = lanes[L_ENERGY * CHUNK + ln]
            rho = add(rho, edge_vector(edges, E_OFFSET, k))
            rho_rate = add(rho_rate, edge_vector(edges, E_RATE, k))
            energy += edges[E_ENERGY * EDGE_BLOCK + k]
            q_min = min(q_min, edges[E_Q * EDGE_BLOCK + k])
        set_lane(lanes, L_RHO, ln, rho)
        set_lane(lanes, L_RHO_RATE, ln, rho_rate)
        lanes[L_ENERGY * CHUNK + ln] = energy
        return q_min

    @inline_jit
    def chunk_pairs(i0, n, tt, offsets, neighbours, distances, d_max, g, edges, edge_lanes, lanes):
        """rho_i = sum_j g(q) dT, its rate sum_j J_ij (T_i' - T_j') and sum_j U_Rij over the pairs with
        q < R^2 in the rows of agents i0 .. i0 + n - 1, into their lanes (each sum in its row's order,
        from 0); returns the nearest q among them. The candidates whose build distance is below d_max
        go through `edges` EDGE_BLOCK at a time: gathered from the neighbours' rows, their terms
        computed, then summed."""
        for f in range(L_RHO, L_ENERGY + 1):
            for ln in range(CHUNK):
                lanes[f * CHUNK + ln] = 0.0
        q_min = INF
        k = 0
        for ln in range(n):
            i = i0 + ln
            e, end = offsets[i], offsets[i + 1]
            done = e == end
            while not done:
                e, k, done = pair_differences(i, ln, e, end, tt, neighbours, distances, d_max, edges, edge_lanes, k)
                if k == EDGE_BLOCK:
                    pair_terms(k, g, edges)
                    q_min = min(q_min, pair_sums(k, edges, edge_lanes, lanes))
                    k = 0
        if k > 0:
            pair_terms(k, g, edges)
            q_min = min(q_min, pair_sums(k, edges, edge_lanes, lanes))
        return q_min

    # ---- passes over all agents: a prange over chunks whose bodies are inlined

    @inline_jit
    def transform_chunk(c, frame, origin, rows, tt):
        a = block(frame, A)
        a_rate = block(frame, A_RATE)
        x_o = origin_row(origin, ORIGIN)
        x_o_rate = origin_row(origin, ORIGIN_RATE)
        for i in range(c * CHUNK, min((c + 1) * CHUNK, rows.shape[0])):
            dx = sub(get(rows, i, 0), x_o)
            put(tt, i, 0, mv(a, dx))
            put(tt, i, D, add(mv(a_rate, dx), mv(a, sub(get(rows, i, V), x_o_rate))))

    @parallel_jit
    def transform_pass(frame, origin, rows, tt):
        """(T, T') = (A (x - x_o), A' (x - x_o) + A (v - x_o')) of the state y into tt."""
        for c in prange(-(-rows.shape[0] // CHUNK)):
            transform_chunk(c, frame, origin, rows, tt)

    @jit  # called once per chunk (with one array, the chunk's own): array analysis cannot take its tuples
    def control_lanes(g, a, a_rate, a_accel, a_inv, b, x_o, x_o_rate, lanes):
        """control_law on every lane of a chunk: one loop without branches or calls over contiguous
        fields, which the compiler vectorizes (4 lanes per instruction with AVX2)."""
        for ln in range(CHUNK):
            out = control_law(g, a, a_rate, a_accel, a_inv, b, x_o, x_o_rate, lane(lanes, L_STATE, ln),
                              lane(lanes, L_STATE + V, ln), lanes[(L_STATE + MASS_HAT) * CHUNK + ln],
                              lanes[(L_STATE + DAMPING_HAT) * CHUNK + ln], lanes[(L_STATE + BETA_HAT) * CHUNK + ln],
                              lanes[(L_STATE + DELTA) * CHUNK + ln], lane(lanes, L_ZETA, ln),
                              lane(lanes, L_ZETA_RATE, ln), lanes[L_DISTURBANCE * CHUNK + ln])
            set_lane(lanes, L_V_DOT, ln, out[5])
            lanes[L_MASS_HAT_DOT * CHUNK + ln] = out[6]
            lanes[L_DAMPING_HAT_DOT * CHUNK + ln] = out[7]
            lanes[L_BETA_HAT_DOT * CHUNK + ln] = out[8]
            lanes[L_DELTA_DOT * CHUNK + ln] = out[9]

    @inline_jit
    def stage_chunk(c, stage, t, dt, frame, origin, next_frame, next_origin, staying, rows, tt, tt_next,
                    offsets, neighbours, distances, d_max, fresh_disturbance, law, stats):
        g = scalars(law)
        # (one tuple per statement: the parfor pass's array analysis misreads unpacked tuples of tuples)
        a = block(frame, A)
        a_rate = block(frame, A_RATE)
        a_accel = block(frame, A_ACCEL)
        a_inv = block(frame, A_INV)
        b = block(frame, B)
        x_o = origin_row(origin, ORIGIN)
        x_o_rate = origin_row(origin, ORIGIN_RATE)
        a_next = block(next_frame, A)
        a_rate_next = block(next_frame, A_RATE)
        x_o_next = origin_row(next_origin, ORIGIN)
        x_o_rate_next = origin_row(next_origin, ORIGIN_RATE)
        m_stay = block(staying, 0)
        amplitude, alpha = g[AMPLITUDE], g[ALPHA]
        state = 0 if stage == 1 else STAGE  # this stage's state: y at stage 1, the stage state after
        i0 = c * CHUNK
        n = min(CHUNK, rows.shape[0] - i0)
        lanes = np.empty(N_LANE_FIELDS * CHUNK)
        edges = np.empty(N_EDGE_FIELDS * EDGE_BLOCK)
        edge_lanes = np.empty(EDGE_BLOCK, dtype=np.int64)

        q_min = chunk_pairs(i0, n, tt, offsets, neighbours, distances, d_max, g, edges, edge_lanes, lanes)
        for ln in range(n):
            i = i0 + ln
            position = get(tt, i, 0)
            region = region_terms(g, position, get(tt, i, D))
            set_lane(lanes, L_ZETA, ln, add(mul(alpha, region[0]), lane(lanes, L_RHO, ln)))
            set_lane(lanes, L_ZETA_RATE, ln, add(mul(alpha, region[1]), lane(lanes, L_RHO_RATE, ln)))
            if fresh_disturbance:
                disturbance = amplitude * math.sin(rows[i, FREQUENCY] * t)
                rows[i, DISTURBANCE] = disturbance
            else:
                disturbance = rows[i, DISTURBANCE]
            lanes[L_DISTURBANCE * CHUNK + ln] = disturbance
            for k in range(WIDTH):
                lanes[(L_STATE + k) * CHUNK + ln] = rows[i, state + k]
        for f in range(N_LANE_INPUTS):  # a short last chunk: its empty lanes repeat its first agent
            for ln in range(n, CHUNK):
                lanes[f * CHUNK + ln] = lanes[f * CHUNK]

        control_lanes(g, a, a_rate, a_accel, a_inv, b, x_o, x_o_rate, lanes)

        # RK4 bookkeeping, the next stage's T and T', the chunk's partial results
        finite = True
        ride_lo = (INF, INF, INF)
        ride_hi = (-INF, -INF, -INF)
        stay_lo = (INF, INF, INF)
        stay_hi = (-INF, -INF, -INF)
        for ln in range(n):
            i = i0 + ln
            x_next = rk4_vector(stage, dt, rows, i, 0, lane(lanes, L_STATE + V, ln))
            v_next = rk4_vector(stage, dt, rows, i, V, lane(lanes, L_V_DOT, ln))
            rk4_number(stage, dt, rows, i, MASS_HAT, lanes[L_MASS_HAT_DOT * CHUNK + ln])
            rk4_number(stage, dt, rows, i, DAMPING_HAT, lanes[L_DAMPING_HAT_DOT * CHUNK + ln])
            rk4_number(stage, dt, rows, i, BETA_HAT, lanes[L_BETA_HAT_DOT * CHUNK + ln])
            rk4_number(stage, dt, rows, i, DELTA, lanes[L_DELTA_DOT * CHUNK + ln])
            dx = sub(x_next, x_o_next)
            position = mv(a_next, dx)
            position_rate = add(mv(a_rate_next, dx), mv(a_next, sub(v_next, x_o_rate_next)))
            put(tt_next, i, 0, position)
            put(tt_next, i, D, position_rate)
            # every state part reaches T' within a stage, so a non-finite state shows here
            finite = finite and dot(position, position) + dot(position_rate, position_rate) < INF
            reference = get(rows, i, REF)
            ride = sub(position, reference)
            stay = sub(position, mv(m_stay, reference))
            ride_lo = vmin(ride_lo, ride)
            ride_hi = vmax(ride_hi, ride)
            stay_lo = vmin(stay_lo, stay)
            stay_hi = vmax(stay_hi, stay)
        stats[c, 0], stats[c, 1] = 1.0 if finite else 0.0, q_min
        for k in range(D):
            stats[c, RIDE + k], stats[c, RIDE + D + k] = ride_lo[k], ride_hi[k]
            stats[c, STAY + k], stats[c, STAY + D + k] = stay_lo[k], stay_hi[k]

    @parallel_jit
    def stage_pass(stage, t, dt, frame, origin, next_frame, next_origin, staying, rows, tt, tt_next,
                   offsets, neighbours, distances, d_max, fresh_disturbance, law, stats):
        """RK4 stage `stage` at time t for every agent: pair sums from (T, T') in tt, controller and
        plant, RK4 bookkeeping, then the next stage's (T, T') (at `next_frame`) into tt_next. Chunk c
        writes stats[c] (see N_STATS) for the next stage's T, with M = `staying`."""
        for c in prange(stats.shape[0]):
            stage_chunk(c, stage, t, dt, frame, origin, next_frame, next_origin, staying, rows, tt, tt_next,
                        offsets, neighbours, distances, d_max, fresh_disturbance, law, stats)

    @jit  # a plain call per chunk: the checks' pass, not a hot one (and array analysis cannot take its tuples)
    def evaluate_chunk(c, t, frame, origin, rows, tt, offsets, neighbours, distances, d_max, law, out_vectors,
                       out_numbers):
        g = scalars(law)
        a, a_rate, a_accel, a_inv, b = (block(frame, A), block(frame, A_RATE), block(frame, A_ACCEL),
                                        block(frame, A_INV), block(frame, B))
        x_o, x_o_rate = origin_row(origin, ORIGIN), origin_row(origin, ORIGIN_RATE)
        i0, i1 = c * CHUNK, min((c + 1) * CHUNK, rows.shape[0])
        lanes = np.empty(N_LANE_FIELDS * CHUNK)
        edges = np.empty(N_EDGE_FIELDS * EDGE_BLOCK)
        edge_lanes = np.empty(EDGE_BLOCK, dtype=np.int64)
        q_min = chunk_pairs(i0, i1 - i0, tt, offsets, neighbours, distances, d_max, g, edges, edge_lanes, lanes)
        for i in range(i0, i1):
            ln = i - i0
            position, position_rate = get(tt, i, 0), get(tt, i, D)
            rho, rho_rate, energy = lane(lanes, L_RHO, ln), lane(lanes, L_RHO_RATE, ln), lanes[L_ENERGY * CHUNK + ln]
            xi, hess_rate, region_energy = region_terms(g, position, position_rate)
            zeta, zeta_rate = add(mul(g[ALPHA], xi), rho), add(mul(g[ALPHA], hess_rate), rho_rate)
            disturbance = g[AMPLITUDE] * math.sin(rows[i, FREQUENCY] * t)
            (xr_dot, xr_ddot, s, robust, tau, v_dot, mass_hat_dot, damping_hat_dot, beta_hat_dot,
             delta_dot) = control_law(g, a, a_rate, a_accel, a_inv, b, x_o, x_o_rate, get(rows, i, 0), get(rows, i, V),
                                      rows[i, MASS_HAT], rows[i, DAMPING_HAT], rows[i, BETA_HAT], rows[i, DELTA], zeta,
                                      zeta_rate, disturbance)
            for k, u in enumerate((position, position_rate, xi, rho, zeta, zeta_rate, xr_dot, xr_ddot, s, robust, tau,
                                   v_dot)):
                out_vectors[k, i, 0] = u[0]
                out_vectors[k, i, 1] = u[1]
                if D == 3:
                    out_vectors[k, i, 2] = u[2]
            out_numbers[0, i], out_numbers[1, i], out_numbers[2, i] = mass_hat_dot, damping_hat_dot, beta_hat_dot
            out_numbers[3, i], out_numbers[4, i], out_numbers[5, i] = delta_dot, region_energy, 0.5 * energy
            out_numbers[6, i], out_numbers[7, i] = disturbance, q_min

    @parallel_jit
    def evaluate_terms(t, frame, origin, rows, tt, offsets, neighbours, distances, d_max, law, out_vectors,
                       out_numbers):
        """Every term (TERM_VECTORS, TERM_NUMBERS) of the closed loop at the state y, whose (T, T')
        are in tt (for the checks)."""
        for c in prange(-(-rows.shape[0] // CHUNK)):
            evaluate_chunk(c, t, frame, origin, rows, tt, offsets, neighbours, distances, d_max, law,
                           out_vectors, out_numbers)

    # ---- the Verlet list: a cell grid, agents renumbered into cell order, rows sorted by distance

    @inline_jit
    def scan_cells(i, points, cell, cells, cell_start, cutoff2, neighbours, squared, at):
        """Counts agent i's candidates j != i with |p_i - p_j|^2 < cutoff^2 in the 3^n cells around
        its own; writes them (and their squared distances) from index `at` on unless `neighbours` is
        empty. The cells of the last axis are consecutive: one range of agents per (x[, y]) cell."""
        count = 0
        p = get(points, i, 0)
        last = D - 1
        low, high = max(cell[last] - 1, 0), min(cell[last] + 1, cells[last] - 1)
        y_low, y_high = (max(cell[1] - 1, 0), min(cell[1] + 2, cells[1])) if D == 3 else (0, 1)
        for cx in range(max(cell[0] - 1, 0), min(cell[0] + 2, cells[0])):
            for cy in range(y_low, y_high):
                first_cell = (cx * cells[1] + cy) * cells[2]  # key of cell (cx, cy[, 0]); cells[2] = 1 in 2-D
                for j in range(cell_start[first_cell + low], cell_start[first_cell + high + 1]):
                    d = sub(p, get(points, j, 0))
                    q = dot(d, d)
                    if j != i and q < cutoff2:
                        if neighbours.size:
                            neighbours[at + count], squared[at + count] = j, q
                        count += 1
        return count

    @parallel_jit
    def build_list(points, cutoff):
        """(perm, offsets, neighbours, distances): the agents in cell order (new agent k is old agent
        perm[k]) and, in the new numbering, every pair closer than `cutoff` in compressed rows, each
        sorted by distance. Cells are at least `cutoff` wide and at most ~2 per agent."""
        n_agents = points.shape[0]
        low, high = np.full(D, INF), np.full(D, -INF)
        for i in range(n_agents):
            for k in range(D):
                low[k], high[k] = min(low[k], points[i, k]), max(high[k], points[i, k])
        size = cutoff
        cells = np.ones(3, dtype=np.int64)
        while True:
            for k in range(D):
                cells[k] = int((high[k] - low[k]) / size) + 1
            if cells[0] * cells[1] * cells[2] <= 2 * n_agents + 16:
                break
            size *= 1.25
        cell_of = np.zeros((n_agents, 3), dtype=np.int64)
        key = np.empty(n_agents, dtype=np.int64)
        for i in prange(n_agents):
            for k in range(D):
                cell_of[i, k] = min(int((points[i, k] - low[k]) / size), cells[k] - 1)
            key[i] = (cell_of[i, 0] * cells[1] + cell_of[i, 1]) * cells[2] + cell_of[i, 2]
        # a stable counting sort by cell
        n_cells = cells[0] * cells[1] * cells[2]
        cell_start = np.zeros(n_cells + 1, dtype=np.int64)
        for i in range(n_agents):
            cell_start[key[i] + 1] += 1
        for c in range(n_cells):
            cell_start[c + 1] += cell_start[c]
        fill = cell_start[:-1].copy()
        perm = np.empty(n_agents, dtype=np.int64)
        for i in range(n_agents):
            perm[fill[key[i]]] = i
            fill[key[i]] += 1
        sorted_points = np.empty((n_agents, D))
        sorted_cells = np.empty((n_agents, 3), dtype=np.int64)
        for k in prange(n_agents):
            for m in range(D):
                sorted_points[k, m] = points[perm[k], m]
            for m in range(3):
                sorted_cells[k, m] = cell_of[perm[k], m]
        cutoff2 = cutoff * cutoff
        no_neighbours, no_squared = np.empty(0, dtype=np.int32), np.empty(0)
        offsets = np.zeros(n_agents + 1, dtype=np.int64)
        for k in prange(n_agents):
            offsets[k + 1] = scan_cells(k, sorted_points, sorted_cells[k], cells, cell_start, cutoff2, no_neighbours,
                                        no_squared, 0)
        for k in range(n_agents):
            offsets[k + 1] += offsets[k]
        neighbours = np.empty(offsets[n_agents], dtype=np.int32)
        squared = np.empty(offsets[n_agents])
        for k in prange(n_agents):
            first = offsets[k]
            scan_cells(k, sorted_points, sorted_cells[k], cells, cell_start, cutoff2, neighbours, squared, first)
            for e in range(first + 1, offsets[k + 1]):  # insertion sort of the short row by distance
                q, j, f = squared[e], neighbours[e], e
                while f > first and squared[f - 1] > q:
                    squared[f], neighbours[f] = squared[f - 1], neighbours[f - 1]
                    f -= 1
                squared[f], neighbours[f] = q, j
        return perm, offsets, neighbours, np.sqrt(squared)

    @parallel_jit
    def permute(rows, tt, order, perm):
        """Renumbers every per-agent array: new agent k is old agent perm[k]."""
        old_rows, old_tt, old_order = rows.copy(), tt.copy(), order.copy()
        for k in prange(perm.shape[0]):
            old = perm[k]
            for m in range(rows.shape[1]):
                rows[k, m] = old_rows[old, m]
            for m in range(2 * D):
                tt[k, m] = old_tt[old, m]
            order[k] = old_order[old]

    @jit
    def rebuild(rows, tt, order, frame, reference, law):
        """A fresh list at T (the first D columns of tt), the agents renumbered into cell order;
        T_ref = T and reference = [A, A^-1] of `frame`. Returns the list (offsets,
        neighbours, distances)."""
        perm, offsets, neighbours, distances = build_list(tt[:, :D].copy(), law[CUTOFF])
        permute(rows, tt, order, perm)
        for i in range(rows.shape[0]):
            for k in range(D):
                rows[i, REF + k] = tt[i, k]
        reference[0] = frame[A]
        reference[1] = frame[A_INV]
        return offsets, neighbours, distances

    @jit
    def box_diagonal(stats, first):
        """Diagonal of the union of the chunks' boxes whose min corners are stats[:, first:first + D]."""
        d2 = 0.0
        for k in range(D):
            side = np.max(stats[:, first + D + k]) - np.min(stats[:, first + k])
            d2 += side * side
        return math.sqrt(d2)

    @jit
    def advance(first_step, steps, dt, motion, law, rows, tt, tt_other, order, offsets, neighbours, distances,
                reference, stats, fresh_list):
        """RK4 steps first_step .. first_step + steps - 1 (step k at time k dt, stage times t, t + dt/2,
        t + dt/2, (k + 1) dt) from the state y, with its (T, T') in tt and `stats` describing them
        (unless `fresh_list`: then the list is built first); tt_other is the other stage's buffer.
        Returns (status, steps taken, the buffer now holding (T, T') of y, the list (offsets,
        neighbours, distances), builds, nearest q)."""
        center_t, center_v, scale_t, scale_v, angle_t, angle_v = motion
        sensing_range = math.sqrt(law[RANGE2])
        cutoff, min2 = law[CUTOFF], law[MIN2]
        builds = 0
        valid, d_max = False, 0.0
        staying = np.zeros((1, D, D))
        frame, origin = frame_at(center_t, center_v, scale_t, scale_v, angle_t, angle_v, first_step * dt)
        for step in range(first_step, first_step + steps):
            t = step * dt
            half_frame, half_origin = frame_at(center_t, center_v, scale_t, scale_v, angle_t, angle_v, t + 0.5 * dt)
            end_frame, end_origin = frame_at(center_t, center_v, scale_t, scale_v, angle_t, angle_v, (step + 1) * dt)
            for stage in range(1, 5):
                if stage == 1:
                    stage_t, fr, org = t, frame, origin
                elif stage < 4:
                    stage_t, fr, org = t + 0.5 * dt, half_frame, half_origin
                else:
                    stage_t, fr, org = (step + 1) * dt, end_frame, end_origin
                next_fr, next_org = (half_frame, half_origin) if stage < 3 else (end_frame, end_origin)
                if not fresh_list:
                    if np.min(stats[:, 0]) == 0.0:
                        return NON_FINITE, step - first_step, tt, offsets, neighbours, distances, builds, INF
                    ride, stay = box_diagonal(stats, RIDE), box_diagonal(stats, STAY)
                    change = matmul(reference[0], fr[A_INV]) - np.eye(D)
                    shrink = 1.0 / (1.0 + math.sqrt(np.sum(change * change)))  # <= sigma_min(A A_ref^-1)
                    # the list holds every pair within R while one of the two bounds says so
                    valid = (cutoff - ride >= sensing_range + MARGIN
                             or shrink * cutoff - stay >= sensing_range + MARGIN)
                    d_max = min(sensing_range + ride, (sensing_range + stay) / shrink) + MARGIN
                if fresh_list or not valid:
                    offsets, neighbours, distances = rebuild(rows, tt, order, fr, reference, law)
                    builds += 1
                    fresh_list = False
                    d_max = sensing_range + MARGIN
                staying[0] = matmul(next_fr[A], reference[1])  # M = A A_ref^-1 at the next stage
                # a sin(w i t): fresh at stage 2 (stage 3 has its time) and stage 4 (the next step's
                # stage 1 has its time), and at the first stage of the run
                fresh = stage == 2 or stage == 4 or (stage == 1 and step == first_step)
                stage_pass(stage, stage_t, dt, fr, org, next_fr, next_org, staying, rows, tt, tt_other,
                           offsets, neighbours, distances, d_max, fresh, law, stats)
                tt, tt_other = tt_other, tt
                q_min = np.min(stats[:, 1])
                if q_min <= min2:
                    return COLLISION, step - first_step, tt, offsets, neighbours, distances, builds, q_min
            frame, origin = end_frame, end_origin
        return OK, steps, tt, offsets, neighbours, distances, builds, INF

    return transform_pass, evaluate_terms, rebuild, advance, N_STATS


class NumbaPeer:
    """The closed loop of one scenario: `evaluate` at any state, `simulate` from the initial one.
    Every array in and out is in the scenario's agent order."""

    def __init__(self, scenario):
        p = self.p = common.parameters(scenario)
        center = np.zeros(3)
        center[:p.dim] = p.ball_center
        range2, min2 = p.sensing_range ** 2, p.min_distance ** 2
        law = np.zeros(N_LAW)
        law[QUADRATIC] = 1.0 if p.quadratic else 0.0
        law[[CENTER_X, CENTER_Y, CENTER_Z]] = center
        law[RADIUS2], law[K_G], law[K_P], law[RANGE2], law[MIN2] = p.ball_radius ** 2, p.k_g, p.k_p, range2, min2
        law[PAIR_COEF] = 4.0 * p.k_p * (range2 - min2)
        law[CUTOFF] = p.sensing_range * (1.0 + SKIN_FRACTION)
        law[K_S], law[K_THETA], law[K_BETA], law[K_DELTA] = p.k_s, p.k_theta, p.k_beta, p.k_delta
        law[ALPHA], law[MASS], law[DAMPING], law[AMPLITUDE] = p.alpha, p.mass, p.damping, p.disturbance_amplitude
        self.law = law
        self.columns = layout(p.dim)
        self._transform, self._evaluate, self._rebuild, self._advance, self._n_stats = kernels(p.dim)
        #: Verlet list builds of the last `simulate`.
        self.builds = 0

    def _arrays(self, x, v, theta_hat, beta_hat, delta):
        """The agents' rows (caller's order), an empty (T, T') buffer and the order (agent k here is
        the caller's order[k])."""
        n_agents, dim, c = x.shape[0], self.p.dim, self.columns
        rows = np.zeros((n_agents, c["ROW"]))
        rows[:, :dim], rows[:, dim:2 * dim] = x, v
        rows[:, 2 * dim], rows[:, 2 * dim + 1] = theta_hat[:, 0], theta_hat[:, 1]
        rows[:, 2 * dim + 2], rows[:, 2 * dim + 3] = beta_hat, delta
        rows[:, c["FREQUENCY"]] = self.p.disturbance_frequency * np.arange(1, n_agents + 1, dtype=float)  # w i
        return rows, np.zeros((n_agents, 2 * dim)), np.arange(n_agents)

    def evaluate(self, t: float, x, v, theta_hat, beta_hat, delta) -> dict[str, np.ndarray]:
        """Every term of controller (3) at time t, named as tests/reference.py's `evaluate` names them
        (with P_G, the region potential, and U = sum_{i<j} U_Rij)."""
        rows, tt, order = self._arrays(np.asarray(x, float), np.asarray(v, float), np.asarray(theta_hat, float),
                                       np.asarray(beta_hat, float), np.asarray(delta, float))
        frame, origin = common.frame(*self.p.motion, float(t))
        self._transform(frame, origin, rows, tt)
        reference = np.zeros((2, self.p.dim, self.p.dim))  # rebuild writes [A, A^-1] of the frame here
        offsets, neighbours, distances = self._rebuild(rows, tt, order, frame, reference, self.law)
        out_vectors = np.empty((len(TERM_VECTORS), rows.shape[0], self.p.dim))
        out_numbers = np.empty((len(TERM_NUMBERS), rows.shape[0]))
        self._evaluate(float(t), frame, origin, rows, tt, offsets, neighbours, distances,
                       self.p.sensing_range + MARGIN, self.law, out_vectors, out_numbers)
        terms = {}
        for names, values in ((TERM_VECTORS, out_vectors), (TERM_NUMBERS, out_numbers)):
            for name, value in zip(names, values):
                terms[name] = np.empty_like(value)
                terms[name][order] = value  # agent k here is the caller's order[k]
        min2 = self.law[MIN2]
        if terms["nearest_q"].min() <= min2:
            raise common.Collision(f"collision at t = {t}: q = {terms['nearest_q'].min()} <= r^2 = {min2}")
        terms["theta_hat_dot"] = np.column_stack([terms.pop("mass_hat_dot"), terms.pop("damping_hat_dot")])
        terms["Y"] = np.stack([terms["xr_ddot"], terms["xr_dot"]], axis=-1)
        terms["tau_d"] = np.repeat(terms.pop("disturbance")[:, None], self.p.dim, axis=1)
        terms["U"] = float(terms.pop("pair_energy").sum())
        del terms["nearest_q"]
        return terms

    def simulate(self, steps: int, dt: float) -> dict[str, np.ndarray]:
        """`steps` classical RK4 steps of size dt from the initial state (step k at time k dt); the
        final state x, v, theta_hat, beta_hat, delta. Raises Collision (or FloatingPointError for a
        non-finite state) at the first stage where one occurs."""
        p, dim = self.p, self.p.dim
        rows, tt, order = self._arrays(p.x, p.v, p.theta_hat, p.beta_hat, p.delta)
        frame, origin = common.frame(*p.motion, 0.0)
        self._transform(frame, origin, rows, tt)
        n_chunks = -(-rows.shape[0] // CHUNK)
        stats = np.zeros((n_chunks, self._n_stats))
        status, taken, _, _, _, _, self.builds, q_min = self._advance(
            0, int(steps), float(dt), p.motion, self.law, rows, tt, np.zeros_like(tt), order,
            np.zeros(rows.shape[0] + 1, dtype=np.int64), np.empty(0, dtype=np.int32), np.empty(0),
            np.zeros((2, dim, dim)), stats, True)
        if status == COLLISION:
            raise common.Collision(
                f"collision in step {taken} (t = {taken * dt}): q = {q_min} <= r^2 = {self.law[MIN2]}"
            )
        if status == NON_FINITE:
            raise FloatingPointError(f"non-finite state in step {taken} (t = {taken * dt})")
        state = {}
        for name, value in (("x", rows[:, :dim]), ("v", rows[:, dim:2 * dim]),
                            ("theta_hat", rows[:, 2 * dim:2 * dim + 2]), ("beta_hat", rows[:, 2 * dim + 2]),
                            ("delta", rows[:, 2 * dim + 3])):
            state[name] = np.empty_like(value)
            state[name][order] = value
        return state


def check(n: int = 300, dim: int = 2) -> dict[str, float]:
    """Self-check against tests/reference.py on `peers.checking`'s scenarios, both potentials: the
    errors (max |a - b| / max |b|) of one evaluation at a random state on every term the reference
    returns ("evaluate.<potential>.<term>") and of the state after a short RK4 trajectory over which
    the Verlet list is rebuilt ("trajectory.<potential>.<field>"). Each should be below
    `checking.TOLERANCE` (1e-9)."""
    from . import checking  # imports regiontrack and tests/reference.py, which the peer itself does not need

    errors: dict[str, float] = {}
    for seed, potential in enumerate(("logcosh", "quadratic")):
        sc = checking.scenario(n, dim, potential, seed)
        peer = NumbaPeer(sc)
        t, state = checking.random_state(sc, seed + 10)
        on_evaluation = checking.evaluation_errors(peer, sc, t, state, regiontrack=False)["reference"]
        on_trajectory = checking.trajectory_errors(peer, sc, regiontrack=False)["reference"]
        errors.update({f"evaluate.{potential}.{name}": e for name, e in on_evaluation.items()})
        errors.update({f"trajectory.{potential}.{name}": e for name, e in on_trajectory.items()})
    return errors
