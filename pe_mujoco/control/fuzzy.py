"""Zero-order TSK fuzzy logic controller (eq. 17-19, 23-24) with a population axis.

One controller has 2 inputs (delta, delta_rate), 3 Gaussian MFs per input (eq. 17), 9 rules
(eq. 23) combined with product AND and weighted-average defuzzification (eq. 24). Its 21
parameters are one chromosome, laid out as

    [ c(delta)_1..3, c(delta_rate)_1..3, sigma(delta)_1..3, sigma(delta_rate)_1..3, K_1..9 ]

with rule l = 3 i + j pairing MF i of delta with MF j of delta_rate. A population is an array
``(P, 21)``. One compiled scalar kernel implements eq. (24); the batched calls and the fused
rollouts all use it. On a tensor product of input values (the lookup table's states, stage 1 of
QLBGFC) :func:`membership_tables`, :func:`rule_tables` and :func:`flc_from_tables` give the same
outputs bit for bit with the MFs evaluated once per distinct input value.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

N_INPUTS, N_MFS = 2, 3
N_RULES = N_MFS ** N_INPUTS
N_PARAMS = 2 * N_INPUTS * N_MFS + N_RULES          # 12 premise + 9 consequent = 21
CENTERS = slice(0, 6)
SIGMAS = slice(6, 12)
CONSEQUENTS = slice(12, 21)
INPUT_LIMIT = 1.0                                   # inputs clipped to [-1, 1], as the Q(lambda) states
SIGMA_RANGE = (0.1, 1.5)


def parameter_bounds(steer_limit: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds (21,) of each gene: centres in [-1, 1], sigmas in [0.1, 1.5], K in the steering range."""
    low = np.concatenate([np.full(6, -INPUT_LIMIT), np.full(6, SIGMA_RANGE[0]), np.full(9, -steer_limit)])
    high = np.concatenate([np.full(6, INPUT_LIMIT), np.full(6, SIGMA_RANGE[1]), np.full(9, steer_limit)])
    return low, high


@njit(cache=True)
def membership(x, center, sigma):
    """eq. (17): the Gaussian MF exp(-((x - c) / sigma)^2 / 2)."""
    z = (x - center) / sigma
    return math.exp(-0.5 * z * z)


@njit(cache=True)
def flc_scalar(params, row, delta, delta_rate, steer_limit):
    """eq. (24) for controller `row` of params (P, 21) at one input point (eq. 17 MFs, product AND)."""
    x1 = min(max(delta, -INPUT_LIMIT), INPUT_LIMIT)
    x2 = min(max(delta_rate, -INPUT_LIMIT), INPUT_LIMIT)
    m2_0 = membership(x2, params[row, 3], params[row, 9])        # eq. (17), MFs of delta_rate
    m2_1 = membership(x2, params[row, 4], params[row, 10])
    m2_2 = membership(x2, params[row, 5], params[row, 11])
    numerator = 0.0
    denominator = 0.0
    for i in range(N_MFS):
        m1 = membership(x1, params[row, i], params[row, 6 + i])    # eq. (17), MF i of delta
        k = 12 + N_MFS * i                                 # rules l = 3 i + j, product AND (eq. 23)
        numerator += m1 * (m2_0 * params[row, k] + m2_1 * params[row, k + 1] + m2_2 * params[row, k + 2])
        denominator += m1 * (m2_0 + m2_1 + m2_2)
    u = numerator / max(denominator, 1e-300)                # eq. (24)
    return min(max(u, -steer_limit), steer_limit)


# The same eq. (24) on a tensor product of input values (e.g. the Q(lambda) grid of states), for a
# whole population at once: the MFs (eq. 17) are evaluated once per distinct value of each input, not
# once per point, and the rule sums factor as
#     sum_i mu1_i(x1) (sum_j mu2_j(x2) K_3i+j)  /  sum_i mu1_i(x1) (sum_j mu2_j(x2)).
# Every sum is taken in flc_scalar's order, so the outputs equal flc_scalar's bit for bit; the
# population is the last (contiguous) axis of the tables, so the loops over it vectorise.

def tensor_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(values1, values2, index1, index2): the distinct values of each input over points (L, 2),
    clipped to [-1, 1] as eq. (24)'s inputs are, and each point's index into them
    (points[l] -> (values1[index1[l]], values2[index2[l]])). An n1 x n2 grid has n1 + n2 values."""
    clipped = np.clip(np.asarray(points, dtype=float), -INPUT_LIMIT, INPUT_LIMIT)
    values1, index1 = np.unique(clipped[:, 0], return_inverse=True)
    values2, index2 = np.unique(clipped[:, 1], return_inverse=True)
    return values1, values2, index1.reshape(-1).astype(np.int64), index2.reshape(-1).astype(np.int64)


@njit(cache=True)
def membership_tables(params, values1, values2, mu1, mu2):
    """mu1 (3, n1, P) and mu2 (3, n2, P): every controller's MFs (eq. 17) on each input's values."""
    for i in range(N_MFS):
        for a in range(values1.shape[0]):
            for p in range(params.shape[0]):
                mu1[i, a, p] = membership(values1[a], params[p, i], params[p, 6 + i])
        for b in range(values2.shape[0]):
            for p in range(params.shape[0]):
                mu2[i, b, p] = membership(values2[b], params[p, 3 + i], params[p, 9 + i])


@njit(cache=True)
def rule_tables(params, mu2, weighted2, total2):
    """weighted2 (3, n2, P) = sum_j mu2_j K_3i+j (rules of delta's MF i) and total2 (n2, P) = sum_j mu2_j."""
    for b in range(mu2.shape[1]):
        for i in range(N_MFS):
            k = 12 + N_MFS * i
            for p in range(params.shape[0]):
                weighted2[i, b, p] = mu2[0, b, p] * params[p, k] + mu2[1, b, p] * params[p, k + 1] + mu2[2, b, p] * params[p, k + 2]
        for p in range(params.shape[0]):
            total2[b, p] = mu2[0, b, p] + mu2[1, b, p] + mu2[2, b, p]


@njit(cache=True)
def flc_from_tables(mu1, weighted2, total2, a, b, steer_limit, out):
    """eq. (24) of every controller at the point (values1[a], values2[b]) from rule_tables' tables -> out (P,)."""
    for p in range(out.shape[0]):
        numerator = 0.0 + mu1[0, a, p] * weighted2[0, b, p]
        numerator += mu1[1, a, p] * weighted2[1, b, p]
        numerator += mu1[2, a, p] * weighted2[2, b, p]
        denominator = 0.0 + mu1[0, a, p] * total2[b, p]
        denominator += mu1[1, a, p] * total2[b, p]
        denominator += mu1[2, a, p] * total2[b, p]
        u = numerator / max(denominator, 1e-300)
        out[p] = min(max(u, -steer_limit), steer_limit)


@njit(cache=True)
def _flc_per_game(params, inputs, steer_limit, out):
    for b in range(params.shape[0]):
        out[b] = flc_scalar(params, b, inputs[b, 0], inputs[b, 1], steer_limit)


@njit(cache=True)
def _flc_on_points(params, points, steer_limit, out):
    for p in range(params.shape[0]):
        for point in range(points.shape[0]):
            out[p, point] = flc_scalar(params, p, points[point, 0], points[point, 1], steer_limit)


def _read_only(params: np.ndarray) -> np.ndarray:
    """A read-only view: the fused rollouts get read-only parameter arrays (broadcast views), and
    numba compiles flc_scalar once per array type, so its other callers pass the same type."""
    view = params.view()
    view.flags.writeable = False
    return view


def flc_output(params: np.ndarray, inputs: np.ndarray, steer_limit: float) -> np.ndarray:
    """Steering angle by eq. (24), clipped to [-steer_limit, steer_limit].

    params (P, 21) with inputs (P, 2): controller p at its own point -> (P,).
    params (21,) with inputs (B, 2): one controller at B points -> (B,).
    (Every controller at every point: :func:`flc_on_points`.)
    """
    params = np.asarray(params, dtype=float)
    inputs = np.ascontiguousarray(inputs, dtype=float)
    if params.ndim == 1:
        return flc_on_points(params[None, :], inputs, steer_limit)[0]
    if params.shape[1:] != (N_PARAMS,) or inputs.shape != (params.shape[0], N_INPUTS):
        raise ValueError(f"params must be (P, {N_PARAMS}) and inputs (P, 2), got {params.shape} and {inputs.shape}")
    out = np.empty(params.shape[0])
    _flc_per_game(_read_only(np.ascontiguousarray(params)), inputs, float(steer_limit), out)
    return out


def flc_on_points(params: np.ndarray, points: np.ndarray, steer_limit: float) -> np.ndarray:
    """Every controller of params (P, 21) at every point of points (L, 2) -> (P, L)."""
    params = np.ascontiguousarray(params, dtype=float)
    points = np.ascontiguousarray(points, dtype=float)
    if params.ndim != 2 or params.shape[1] != N_PARAMS or points.ndim != 2 or points.shape[1] != N_INPUTS:
        raise ValueError(f"params must be (P, {N_PARAMS}) and points (L, 2), got {params.shape} and {points.shape}")
    out = np.empty((params.shape[0], points.shape[0]))
    _flc_on_points(_read_only(params), points, float(steer_limit), out)
    return out


def membership_functions(params: np.ndarray, x: np.ndarray) -> np.ndarray:
    """MF values (2, 3, len(x)) of one controller over the points x, for plots (Fig. 5, 6)."""
    centers = params[CENTERS].reshape(N_INPUTS, N_MFS)
    sigmas = params[SIGMAS].reshape(N_INPUTS, N_MFS)
    return np.exp(-0.5 * ((x[None, None, :] - centers[..., None]) / sigmas[..., None]) ** 2)


def decision_table(params: np.ndarray) -> dict:
    """The fuzzy decision table (Tables II, III): K by MF of delta (rows) and delta_rate (columns),
    with each input's MFs ordered by centre and labelled N, Z, P."""
    centers = params[CENTERS].reshape(N_INPUTS, N_MFS)
    rows, cols = np.argsort(centers[0]), np.argsort(centers[1])
    table = params[CONSEQUENTS].reshape(N_MFS, N_MFS)[np.ix_(rows, cols)]
    return {"labels": ["N", "Z", "P"], "delta_centers": centers[0, rows].tolist(),
            "delta_rate_centers": centers[1, cols].tolist(), "K": table.tolist()}
