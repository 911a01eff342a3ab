"""The camera's six velocities from tracked image points, and the frames they are expressed in
(paper §2.4, eqs. 8–20).

A point P = (X, Y, Z) fixed in the world, seen by a camera moving with twist (v, ω) in its own
frame, moves relative to the camera as Ṗ = −ω × P − v (eq. 9), that is (eq. 10, corrected — the
paper prints the first row garbled; docs/design.md, § Errata)

    Ẋ = rY − qZ − u,    Ẏ = pZ − rX − v,    Ż = qX − pY − w.

Its normalised image coordinates x = X/Z, y = Y/Z (eq. 11) then move as ṡ = L v (eqs. 12–14),
with the point's interaction matrix (Chaumette & Hutchinson, "Visual servo control I", IEEE RAM
2006; ViSP ``vpFeaturePoint``; Corke, RVC, ``visjac_p``)

    L = [[−1/Z,   0,   x/Z,   xy,     −(1 + x²),  y],
         [  0,  −1/Z,  y/Z,   1 + y², −xy,       −x]].

The paper's eq. (13) prints the (1,5) element as −(1 + x)²; it is −(1 + x²) (docs/design.md, § Errata).
Stacking the matrices of all tracked points (eq. 15) gives an over-determined linear system for
(u, v, w, p, q, r); the paper solves it by least squares (eq. 16). Tracked points include wrong
matches, so here the solution is robust: a RANSAC over minimal three-point sets (six equations)
finds the consensus, then iteratively reweighted least squares with Tukey's biweight refines it
on all points (Huber, "Robust Statistics", 1981; Fischler & Bolles, CACM 1981).

The image velocity is the finite difference (s_{k+1} − s_k)/Δt over one frame interval, so the
solution is the camera's mean twist over it. Two forms of L are offered: ``current`` — L at frame
k (the paper's) — and ``mean`` — ½(L_k + L_{k+1}) with each frame's own stereo depth, which
cancels the first-order error of linearising over a finite interval (Malis, "Improving vision-
based control using efficient second-order minimization techniques", ICRA 2004).

Frames (eqs. 17–20, Fossen 2011): the camera sits on the body with rotation R_bc = mount_rotation(α)
(rovlib.calibration.geometry) and lever arm r_bc; the body twist follows from v_b = R_bc v_c − ω_b × r_bc,
ω_b = R_bc ω_c; the inertial rates from η̇₁ = J₁(Θ) v_b (eq. 18, R_zyx) and η̇₂ = J₂(Θ) ω_b
(eq. 20, with T(3,3) = cφ/cθ, not the paper's cθ/cφ) using compass heading and IMU roll, pitch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rovlib.core.errors import RovlibError, require_positive
from rovlib.calibration.geometry import mount_rotation
from rovlib.core.kinematics import attitude_transform, rotation_matrix, skew
from rovlib.core.small_arrays import median, norm2

MIN_POINTS = 3  # eq. (16): three points give the six equations for six velocities
MAX_CONDITION = 1e4  # of the column-scaled stacked matrix: above it the points are nearly collinear
RANSAC_ITERATIONS = 64
TUKEY_C = 4.685  # 95 % efficiency at the Gaussian (Huber 1981)


def interaction_matrix(x: np.ndarray, y: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """Stacked point interaction matrices (2N x 6), rows (ẋ₁, ẏ₁, ẋ₂, ẏ₂, ...), eq. (13) corrected."""
    x, y, Z = (np.asarray(a, float).ravel() for a in (x, y, Z))
    L = np.empty((x.size, 2, 6))  # point, (ẋ, ẏ), twist: filled column by column
    inv = 1.0 / Z
    L[:, 0, 0], L[:, 0, 1], L[:, 0, 2] = -inv, 0.0, x * inv
    L[:, 0, 3], L[:, 0, 4], L[:, 0, 5] = x * y, -(1 + x * x), y
    L[:, 1, 0], L[:, 1, 1], L[:, 1, 2] = 0.0, -inv, y * inv
    L[:, 1, 3], L[:, 1, 4], L[:, 1, 5] = 1 + y * y, -x * y, -x
    return L.reshape(-1, 6)


@dataclass(frozen=True)
class VelocityEstimate:
    """A camera twist (u, v, w, p, q, r) in m/s and rad/s, and how far it can be trusted.

    ``valid`` is False when the points could not determine it (too few, nearly collinear, or no
    consensus); the twist is then zeros, never NaN. ``inliers`` marks the points used.
    """

    twist: np.ndarray
    valid: bool
    n_points: int
    n_inliers: int
    residual_rms: float  # normalised image velocity units (1/s) over the inliers
    condition: float
    reason: str
    inliers: np.ndarray
    # standard error of (u, v, w), m/s: sqrt of the trace of that block of the least-squares
    # covariance s^2 (L^T L)^-1 over the inliers, s^2 their residual variance (``speed_std``)
    speed_std: float = np.inf
    # with a rotation prior: the rotation (p, q, r) the inliers' flow gives alone, and its
    # information matrix (3 x 3, (rad/s)^-2), for learning the gyro's bias (``rotation_alone``)
    rotation_alone: np.ndarray | None = None
    rotation_information: np.ndarray | None = None
    # the least-squares covariance of the whole twist (6 x 6, (m/s, rad/s)^2, the points' frame)
    # whose translational trace ``speed_std`` is: None where it cannot be had (``twist_covariance``)
    covariance: np.ndarray | None = None

    @staticmethod
    def invalid(n_points: int, reason: str, condition: float = np.inf) -> VelocityEstimate:
        return VelocityEstimate(np.zeros(6), False, n_points, 0, 0.0, float(condition), reason,
                                np.zeros(n_points, bool))


def solve_velocity(s_first: np.ndarray, s_second: np.ndarray, Z_first: np.ndarray, dt: float,
                   Z_second: np.ndarray | None = None, jacobian: str = "mean",
                   robust: bool = True, rng: np.random.Generator | None = None,
                   inlier_threshold: float | None = None,
                   sampling: str = "sequential",
                   rotation_prior: tuple | None = None) -> VelocityEstimate:
    """The camera twist that moves normalised points ``s_first`` (N x 2, depths Z_first) to
    ``s_second`` in ``dt`` seconds (eqs. 13–16), robustly; see the module docstring.

    ``jacobian``: ``current`` (L at the first frame, the paper's) or ``mean`` (needs Z_second).
    Points with non-finite coordinates or non-positive depth are left out before solving.
    ``inlier_threshold`` (normalised units per second) defaults to 3 px of image motion per
    frame at f = 864 px. ``sampling``: how RANSAC draws its three-point sets from ``rng`` —
    ``sequential`` (one ``rng.choice`` per set, the original draw) or ``vectorised`` (all sets at
    once, the same distribution in a fraction of the time; the tracking front end's).

    ``rotation_prior``: (ω, σ), the camera's angular rate over the interval measured by a gyro
    (rad/s, in the points' frame) and its standard error per axis (rad/s, the gyro's noise and
    residual bias): a Gaussian prior on (p, q, r). Over a flat bottom a narrow view tells a surge
    v from a pitch rate p poorly (ẏ = −v/Z + (1 + y²) p, and 1 + y² is within 11 % of 1 over the
    paper's view), so the error of v follows Z times that of p; the prior pins p down. The
    consensus is then found on the translation alone (two-point sets, ω at the prior) and the
    refinement is the maximum a posteriori twist: the flow rows and three prior rows weighted by
    the flow's robust scale over σ (a visual-inertial solve, ``pipeline.FAST_GYRO``).
    """
    dt = require_positive("dt", dt)
    if jacobian not in ("current", "mean"):
        raise RovlibError(f"jacobian must be 'current' or 'mean', got {jacobian!r}")
    s1 = np.asarray(s_first, float).reshape(-1, 2)
    s2 = np.asarray(s_second, float).reshape(-1, 2)
    Z1 = np.asarray(Z_first, float).ravel()
    if not (len(s1) == len(s2) == len(Z1)):
        raise RovlibError(f"point counts differ: {len(s1)}, {len(s2)} and {len(Z1)} depths")
    use_mean = jacobian == "mean"
    if use_mean:
        if Z_second is None:
            raise RovlibError("jacobian 'mean' needs the second frame's depths Z_second")
        Z2 = np.asarray(Z_second, float).ravel()
        if len(Z2) != len(Z1):
            raise RovlibError(f"{len(Z2)} second-frame depths for {len(Z1)} points")
    good = np.isfinite(s1).all(1) & np.isfinite(s2).all(1) & np.isfinite(Z1) & (Z1 > 0)
    if use_mean:
        good &= np.isfinite(Z2) & (Z2 > 0)
    n = int(good.sum())
    if n < MIN_POINTS:
        return _padded(VelocityEstimate.invalid(n, f"{n} usable points, {MIN_POINTS} needed"), good)
    s1, s2, Z1 = s1[good], s2[good], Z1[good]
    L = interaction_matrix(s1[:, 0], s1[:, 1], Z1)
    if use_mean:
        L = 0.5 * (L + interaction_matrix(s2[:, 0], s2[:, 1], Z2[good]))
    sdot = ((s2 - s1) / dt).ravel()
    condition = _condition(L)
    if not np.isfinite(condition) or condition > MAX_CONDITION:
        return _padded(VelocityEstimate.invalid(n, f"ill-conditioned points (condition "
                                                   f"{condition:.3g})", condition), good)
    threshold = inlier_threshold if inlier_threshold is not None else 3.0 / 864.0 / dt
    prior = _prior(rotation_prior)
    if robust:
        if sampling not in ("sequential", "vectorised"):
            raise RovlibError(f"sampling must be 'sequential' or 'vectorised', got {sampling!r}")
        twist, inliers = _robust_solve(L, sdot, threshold, rng or np.random.default_rng(0),
                                       sampling == "vectorised", prior)
    else:
        twist, inliers = _lstsq(L, sdot, prior), np.ones(n, bool)
    if twist is None or inliers.sum() < MIN_POINTS:
        return _padded(VelocityEstimate.invalid(n, "no consensus among the tracked points",
                                                condition), good)
    if inliers.all():  # most frames: every point agrees, the inliers' rows are all of L
        L_in, sdot_in = L, sdot
    else:
        rows = np.repeat(inliers, 2)
        L_in, sdot_in = L[rows], sdot[rows]
    residual = L_in @ twist - sdot_in
    if not np.all(np.isfinite(twist)):
        return _padded(VelocityEstimate.invalid(n, "non-finite solution", condition), good)
    condition_inliers = condition if L_in is L else _condition(L_in)
    if condition_inliers > MAX_CONDITION:
        return _padded(VelocityEstimate.invalid(n, f"inliers ill-conditioned (condition "
                                                   f"{condition_inliers:.3g})", condition), good)
    alone = (None, None) if prior is None else rotation_alone(L_in, sdot_in, residual)
    covariance = twist_covariance(L_in, residual, None if prior is None else prior[1])
    estimate = VelocityEstimate(twist, True, n, int(inliers.sum()),
                                float(np.sqrt(np.mean(residual ** 2))), condition_inliers, "ok",
                                inliers, _trace_std(covariance), *alone,
                                covariance if covariance is not None and
                                np.isfinite(covariance).all() else None)
    return _padded(estimate, good)


def rotation_alone(L: np.ndarray, sdot: np.ndarray, residual: np.ndarray):
    """(ω, information): the rotation the rows ``L``, ``sdot`` give without any prior (least
    squares, eq. 16) and the inverse of its covariance s² [(LᵀL)⁻¹]_ωω, s² from ``residual``
    (as ``speed_std``); (None, None) if the rows cannot tell it. What vision says of the rates
    on its own, against which a gyro's bias shows (``pipeline.GyroBias``)."""
    rows = len(residual)
    if rows <= 6:
        return None, None
    variance = max(float(residual @ residual) / (rows - 6), 1e-18)
    try:
        covariance = variance * np.linalg.inv(L.T @ L)
        information = np.linalg.inv(covariance[3:, 3:])
    except np.linalg.LinAlgError:
        return None, None
    omega = np.linalg.lstsq(L, sdot, rcond=None)[0][3:]
    if not (np.isfinite(omega).all() and np.isfinite(information).all()):
        return None, None
    return omega, information


def speed_std(L: np.ndarray, residual: np.ndarray, prior_std: float | None = None) -> float:
    """The standard error (m/s) of the translational velocity (u, v, w) solved from the stacked
    rows ``L`` with ``residual`` = L twist - ṡ: sqrt(trace of the (u, v, w) block of
    ``twist_covariance``), inf where it has none."""
    return _trace_std(twist_covariance(L, residual, prior_std))


def twist_covariance(L: np.ndarray, residual: np.ndarray,
                     prior_std: float | None = None) -> np.ndarray | None:
    """The covariance (6 x 6) of the twist solved from the stacked rows ``L`` (2N x 6) with
    ``residual`` = L twist - ṡ: s² (LᵀL)⁻¹, s² = |residual|² / (rows - 6), the least-squares
    covariance under independent errors of equal variance (Å. Björck, *Numerical Methods for Least
    Squares Problems*, SIAM 1996, §1.1). Image noise, mismatches that fit and a depth wrong by a
    little all show in the residuals; few points, or points that tell a surge from a pitch
    poorly, in (LᵀL)⁻¹. With a rotation prior of standard error ``prior_std`` the information of
    (p, q, r) gains 1/σ²: s² (LᵀL + s²/σ² diag(0, 0, 0, 1, 1, 1))⁻¹. None with six rows or fewer
    (no residual variance) or a singular LᵀL. How far it can be trusted on rendered flights:
    docs/ardusub.md (its coverage of the true errors)."""
    rows = len(residual)
    if rows <= 6:
        return None
    variance = float(residual @ residual) / (rows - 6)
    information = L.T @ L
    if prior_std is not None:
        information[3:, 3:] += np.eye(3) * variance / prior_std ** 2
    try:
        return variance * np.linalg.inv(information)
    except np.linalg.LinAlgError:
        return None


def _trace_std(covariance: np.ndarray | None) -> float:
    """sqrt of the trace of the (u, v, w) block of ``covariance``; inf for None."""
    if covariance is None:
        return float("inf")
    return float(np.sqrt(max(np.trace(covariance[:3, :3]), 0.0)))


def _padded(estimate: VelocityEstimate, good: np.ndarray) -> VelocityEstimate:
    """The estimate with ``inliers`` indexed like the caller's points (left-out points False)."""
    full = np.zeros(len(good), bool)
    full[np.flatnonzero(good)[:len(estimate.inliers)]] = estimate.inliers
    return VelocityEstimate(estimate.twist, estimate.valid, estimate.n_points, estimate.n_inliers,
                            estimate.residual_rms, estimate.condition, estimate.reason, full,
                            estimate.speed_std, estimate.rotation_alone,
                            estimate.rotation_information, estimate.covariance)


def _condition(L: np.ndarray) -> float:
    """Condition number after scaling each column to unit norm (units of v and ω differ)."""
    norms = np.linalg.norm(L, axis=0)
    if np.any(norms == 0):
        return np.inf
    # np.linalg.cond's own s_max / s_min, without its wrapper (a quarter of its instructions)
    s = np.linalg.svd(L / norms, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else np.inf


def _prior(rotation_prior):
    """(ω, σ) of a rotation prior as (3-vector, positive float), or None; a RovlibError if bad."""
    if rotation_prior is None:
        return None
    omega, sigma = rotation_prior
    omega = np.asarray(omega, float).ravel()
    if omega.shape != (3,) or not np.isfinite(omega).all():
        raise RovlibError(f"rotation prior must be three finite rates (rad/s), got {omega!r}")
    return omega, require_positive("rotation prior standard error", sigma)


def _lstsq(L, sdot, prior=None, scale=None):
    """Least squares; with a prior (ω, σ) three rows λ (p, q, r) = λ ω appended, λ the flow's
    noise ``scale`` (per coordinate, as L's rows) over σ: the maximum a posteriori twist."""
    if prior is None:
        return np.linalg.lstsq(L, sdot, rcond=None)[0]
    if scale is None:  # the flow's noise from the residuals of the solve with ω at the prior
        twist = _translation_given(L, sdot, prior[0])
        scale = max(1.4826 * float(median(np.abs(L @ twist - sdot))), 1e-9)
    weight = scale / prior[1]
    rows = np.zeros((3, 6))
    rows[:, 3:] = np.eye(3) * weight
    return np.linalg.lstsq(np.vstack([L, rows]), np.concatenate([sdot, weight * prior[0]]),
                           rcond=None)[0]


def _translation_given(L, sdot, omega):
    """The twist (v, ω) with ω fixed and v by least squares on the flow less ω's part."""
    v = np.linalg.lstsq(L[:, :3], sdot - L[:, 3:] @ omega, rcond=None)[0]
    return np.concatenate([v, omega])


def _robust_solve(L, sdot, threshold, rng, vectorised=False, prior=None):
    """RANSAC over three-point sets (two with a rotation prior: the translation alone) for the
    consensus, then Tukey-IRLS on all points."""
    n = L.shape[0] // 2
    per_point = L.reshape(n, 2, 6), sdot.reshape(n, 2)
    best_inliers, best_count = None, -1
    fixed = prior is not None  # the consensus on the translation alone, ω at the prior
    size = 2 if fixed else 3
    if vectorised:  # distinct indices per set: the smallest of n uniform keys
        samples = _smallest(rng.random((RANSAC_ITERATIONS, n)), size) \
            if n > size else np.tile(np.arange(n), (RANSAC_ITERATIONS, 1))
    else:
        samples = np.array([rng.choice(n, size, replace=False) for _ in range(RANSAC_ITERATIONS)])
    A = per_point[0][samples].reshape(RANSAC_ITERATIONS, 2 * size, 6)
    b = per_point[1][samples].reshape(RANSAC_ITERATIONS, 2 * size)
    if fixed:  # four equations in (u, v, w): their normal equations
        b = b - A[..., 3:] @ prior[0]
        A = A[..., :3]
        b = np.einsum("kij,ki->kj", A, b)
        A = np.einsum("kij,kil->kjl", A, A)
    solvable = _solvable(A)  # a degenerate set (collinear points) says nothing
    if solvable.any():
        twists = np.linalg.solve(A[solvable], b[solvable][..., None])[..., 0]
        if fixed:
            twists = np.column_stack([twists, np.tile(prior[0], (len(twists), 1))])
        errors = norm2((L @ twists.T).T.reshape(-1, n, 2) - per_point[1])
        counts = (errors < threshold).sum(axis=1)
        best = int(np.argmax(counts))
        best_inliers, best_count = errors[best] < threshold, counts[best]
    if best_inliers is None or best_count < MIN_POINTS:
        best_inliers = np.ones(n, bool)  # no minimal set agreed: start from all points
    twist = _lstsq(L[np.repeat(best_inliers, 2)], sdot[np.repeat(best_inliers, 2)], prior)
    for _ in range(10):  # IRLS, Tukey biweight on each point's residual norm
        residual = (L @ twist - sdot).reshape(n, 2)
        error = norm2(residual)
        scale = max(1.4826 * median(error[best_inliers]), threshold / 3)
        u = error / (TUKEY_C * scale)
        weights = np.where(u < 1, (1 - u ** 2) ** 2, 0.0)
        if np.count_nonzero(weights) < MIN_POINTS:
            break
        w = np.sqrt(np.repeat(weights, 2))
        # the prior's weight against the flow: the flow's own noise per coordinate over the
        # consensus (not the Tukey scale, which has a floor)
        noise = None if prior is None else \
            max(1.4826 * float(median(np.abs(residual[best_inliers]))), 1e-9)
        updated = _lstsq(L * w[:, None], sdot * w, prior, noise)
        converged = _converged(updated, twist)
        twist = updated
        if converged:
            break
    error = norm2((L @ twist - sdot).reshape(n, 2))
    return twist, error < threshold


def _smallest(keys: np.ndarray, size: int) -> np.ndarray:
    """Each row's ``size`` smallest keys' indices, in ascending order of key: the RANSAC sets.
    ``np.argpartition(keys, size - 1, axis=1)[:, :size]`` gives the same indices in the same
    order on this NumPy (x86-simd-sort sorts each whole row), for 6.6x the instructions of these
    ``size`` passes of argmin (1.42M against 0.22M for 64 rows of 150)."""
    keys = keys.copy()
    rows = np.arange(len(keys))
    chosen = np.empty((len(keys), size), np.intp)
    for j in range(size):
        chosen[:, j] = keys.argmin(axis=1)
        keys[rows, chosen[:, j]] = np.inf
    return chosen


def _solvable(A: np.ndarray) -> np.ndarray:
    """Which of the stacked square systems ``A`` have ``np.linalg.cond(A) < 1e8``, the same answer
    without an SVD for each where a cheaper bound settles it: 64 SVDs of 6 x 6 took 2.41M
    instructions, the inverses and the bound 1.06M. With X the computed inverse and
    r = ||I - A X||_F < 1/2, A⁻¹ = X (A X)⁻¹ and ||(A X)⁻¹||_2 <= 1 / (1 - r) (the Neumann series,
    Golub & Van Loan, *Matrix Computations*, 4th ed., Lemma 2.3.3), so cond_2(A) <=
    ||A||_F ||X||_F / (1 - r): a bound under 1e7 leaves a tenfold margin to 1e8 that neither's
    rounding comes near. It settled 99.9 % of the sets of the bench's flight; those it leaves
    open, or all of them when one is exactly singular, get the SVD."""
    size = A.shape[-1]
    try:
        X = np.linalg.inv(A)
    except np.linalg.LinAlgError:
        return np.linalg.cond(A) < 1e8
    r = np.sqrt(((A @ X - np.eye(size)) ** 2).sum(axis=(1, 2)))
    with np.errstate(over="ignore", invalid="ignore"):  # a nearly singular set: an inf bound
        bound = np.sqrt((A * A).sum(axis=(1, 2)) * (X * X).sum(axis=(1, 2))) / (1 - r)
    solvable = (r < 0.5) & (bound < 1e7)
    open_ = ~solvable
    if open_.any():
        solvable[open_] = np.linalg.cond(A[open_]) < 1e8
    return solvable


def _converged(updated: np.ndarray, twist: np.ndarray) -> bool:
    """IRLS's stopping test, ``np.allclose(updated, twist, rtol=1e-9, atol=1e-12)``: written out
    for a finite ``twist`` (allclose's generic path cost about as much as the step's solve)."""
    if not np.isfinite(twist).all():
        return bool(np.allclose(updated, twist, rtol=1e-9, atol=1e-12))
    return bool((np.abs(updated - twist) <= 1e-12 + 1e-9 * np.abs(twist)).all())


# --- frames (eqs. 17–20) ---------------------------------------------------------------------

def body_twist(camera_twist, tilt_rad: float = 0.0, lever_arm_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The body's twist ν = (u, v, w, p, q, r) from the camera's own twist (v_c, ω_c).

    R_bc = mount_rotation(tilt) (camera -> body); ω_b = R_bc ω_c and, the camera sitting at
    ``lever_arm_m`` in the body frame, v_b = R_bc v_c − ω_b × r_bc.
    """
    twist = np.asarray(camera_twist, float)
    R_bc = mount_rotation(tilt_rad)
    omega_b = R_bc @ twist[3:]
    (a0, a1, a2), (b0, b1, b2) = omega_b.tolist(), np.asarray(lever_arm_m, float).tolist()
    # ω_b × r_bc written out, np.cross's own products and differences (its generic path is
    # most of this function's time, and it runs in every loop: rovlib.live.piloting)
    v_b = R_bc @ twist[:3] - np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
    return np.concatenate([v_b, omega_b])


def body_covariance(camera_covariance, tilt_rad: float = 0.0,
                    lever_arm_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The covariance (6 x 6) of ``body_twist`` from that of the camera's twist: J Σ Jᵀ, J the
    linear map of ``body_twist``, [[R_bc, [r_bc]× R_bc], [0, R_bc]]
    (v_b = R_bc v_c + r_bc × ω_b)."""
    R_bc = mount_rotation(tilt_rad)
    J = np.zeros((6, 6))
    J[:3, :3] = J[3:, 3:] = R_bc
    J[:3, 3:] = skew(np.asarray(lever_arm_m, float)) @ R_bc
    return J @ np.asarray(camera_covariance, float) @ J.T


def inertial_rates(nu, roll: float, pitch: float, heading: float) -> np.ndarray:
    """η̇ = (ẋ, ẏ, ż, φ̇, θ̇, ψ̇) in NED from the body twist and the IMU/compass attitude
    (eqs. 17–20; J₂'s (3,3) element cφ/cθ)."""
    nu = np.asarray(nu, float)
    return np.concatenate([rotation_matrix(roll, pitch, heading) @ nu[:3],
                           attitude_transform(roll, pitch) @ nu[3:]])
