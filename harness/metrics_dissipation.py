"""Work dissipated by joint friction between control instants, from the samples of a run.

The friction law is the symbolic model's, per joint j,
``f_j = Fv_j qd_j + Fs_j sign(qd_j) + Fo_j`` (viscous, Coulomb, offset; N m or N), and the
work it takes out over ``[t_k, t_k+1]`` is

    W_d = sum_j  Fv_j int qd_j^2 dt  +  Fs_j int |qd_j| dt  +  Fo_j (q_j(t_k+1) - q_j(t_k)).

A run keeps the state only at the control instants, so ``q_j(t)`` inside an interval is the
cubic Hermite interpolant of ``(q, qd)`` at its two ends: then ``int qd^2 dt`` is integrated
exactly (a quartic), ``int |qd| dt`` is the total variation of the cubic (split at the roots of
its quadratic rate) and the offset's work is exact.  The interpolant's error is
O(h^4 q^(4)) per interval, so for a smooth run the dissipated work is as accurate as the
integrator's state; across a Coulomb reversal (where ``qdd`` jumps) it is O(h^2).  Where the
acceleration at each interval's start is known too (identification's runs), ``int qd^2 dt`` is
integrated on the quartic that also matches it (error O(h^5)).

A simulator that integrates the regularised law ``Fs tanh(qd / eps)`` instead of ``Fs sign(qd)``
(the reference integrators, :data:`xval.harness.defaults.COULOMB_EPS`) dissipates
``Fs int qd tanh(qd/eps) dt``: :attr:`JointFriction.coulomb_eps` says so, and the difference
from the total variation is integrated by Gauss-Legendre on each monotone piece.  The law itself
is :meth:`JointFriction.coulomb_sign` (:func:`regularised_sign`), which the reference's own
right-hand side uses too (:func:`xval.harness.reference_dissipation.reference_rhs`).

A run can do better than its samples: :mod:`xval.harness.reference_dissipation` integrates
``W_d`` beside the reference's own integration (exact to its tolerance, reversals included), and
:func:`xval.harness.metrics.energy_series` takes a trajectory's ``dissipated`` where it has one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Gauss-Legendre nodes per monotone piece for the regularised Coulomb law's correction.
GAUSS_NODES = 8
#: The three friction kinds of the base parameters and their column in :func:`interval_integrals`.
KINDS = ("friction", "coulomb", "offset")


@dataclass(frozen=True)
class JointFriction:
    """Friction coefficients per joint, and the Coulomb law the simulator integrated.

    Attributes
    ----------
    viscous : numpy.ndarray, shape (n,)
        ``Fv``, N m s/rad (N s/m).
    coulomb : numpy.ndarray, shape (n,)
        ``Fs``, N m (N).
    offset : numpy.ndarray, shape (n,)
        ``Fo``, N m (N).
    coulomb_eps : float or None
        None: the exact ``Fs sign(qd)``; else ``Fs tanh(qd / coulomb_eps)`` (rad/s or m/s).
    """

    viscous: np.ndarray
    coulomb: np.ndarray
    offset: np.ndarray
    coulomb_eps: float | None = None

    @classmethod
    def of_model(cls, model, coulomb_eps: float | None = None) -> "JointFriction":
        """The friction base parameters of a compiled model (kinds ``friction``, ``coulomb``, ``offset``)."""
        from xval.symbolic.standard_parameters import joint_of

        c = np.zeros((3, model.n))
        for k, p in enumerate(model.meta.get("base_parameters", [])):
            if p["kind"] in KINDS:
                c[KINDS.index(p["kind"]), joint_of(p["standard"])] = model.a[k]
        return cls(c[0], c[1], c[2], coulomb_eps)

    @classmethod
    def of_description(cls, desc, coulomb_eps: float | None = None) -> "JointFriction":
        """The same coefficients from a :class:`xval.symbolic.description.RobotDescription` (per joint, its values)."""
        return cls(np.asarray(desc.friction_values(), float), np.asarray(desc.coulomb_values(), float),
                   np.asarray(desc.coulomb_offset_values(), float), coulomb_eps)

    @property
    def any(self) -> bool:
        """Whether any coefficient is non-zero."""
        return bool(np.any(self.viscous) or np.any(self.coulomb) or np.any(self.offset))

    def coulomb_sign(self, qd: np.ndarray) -> np.ndarray:
        """The Coulomb law's sign function: ``sign(qd)``, or :func:`regularised_sign` with ``coulomb_eps``."""
        return np.sign(qd) if self.coulomb_eps is None else regularised_sign(qd, self.coulomb_eps)

    def power_fn(self) -> Callable[[np.ndarray], float]:
        """The power the friction takes out at the rates ``qd`` (shape (n,)), ``qd . f(qd)``, W, as a function.

        ``f(qd) = Fv qd + Fs coulomb_sign(qd) + Fo``: one term per kind, ``Fv . qd^2``,
        ``Fs . (qd coulomb_sign(qd))``, ``Fo . qd``; a kind that is zero on every joint is left out
        (the function is a right-hand side's, called ~1e5 times a run).
        """
        fv, fs, fo = self.viscous, self.coulomb, self.offset
        law = self.coulomb_sign
        terms: list[Callable[[np.ndarray], float]] = []
        if fv.any():
            terms.append(lambda qd: np.dot(fv, qd * qd))
        if fs.any():
            terms.append(lambda qd: np.dot(fs, qd * law(qd)))
        if fo.any():
            terms.append(lambda qd: np.dot(fo, qd))
        if len(terms) == 1:
            return terms[0]
        return lambda qd: sum(term(qd) for term in terms)


def regularised_sign(v: np.ndarray, eps: float) -> np.ndarray:
    """``tanh(v / eps)``: the regularised Coulomb law's sign (:data:`xval.harness.defaults.COULOMB_EPS`)."""
    return np.tanh(v / eps)


def _hermite(q0: np.ndarray, q1: np.ndarray, v0: np.ndarray, v1: np.ndarray, h: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The cubic Hermite interpolant at the fraction ``s`` of the interval (broadcasting)."""
    s2, s3 = s * s, s * s * s
    return (2 * s3 - 3 * s2 + 1) * q0 + (s3 - 2 * s2 + s) * h * v0 + (-2 * s3 + 3 * s2) * q1 + (s3 - s2) * h * v1


def _rate_coefficients(q0, q1, v0, v1, h):
    """``(A, B, C)`` of the interpolant's rate ``qd(s) = A s^2 + B s + C`` on s in [0, 1]."""
    D = (q1 - q0) / h
    return -6 * D + 3 * v0 + 3 * v1, 6 * D - 4 * v0 - 2 * v1, v0


def _breakpoints(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Sorted ``[0, r1, r2, 1]`` per entry, the rate's roots inside (0, 1) (else clipped to 1), shape (..., 4)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = B * B - 4 * A * C
        sq = np.sqrt(np.where(disc > 0, disc, np.nan))
        quad = np.abs(A) > 1e-14 * (np.abs(B) + np.abs(C) + 1e-300)
        r1 = np.where(quad, (-B - sq) / (2 * A), np.where(B != 0, -C / B, np.nan))
        r2 = np.where(quad, (-B + sq) / (2 * A), np.nan)
    roots = [np.where(np.isfinite(r) & (r > 0) & (r < 1), r, 1.0) for r in (r1, r2)]
    z, o = np.zeros_like(A), np.ones_like(A)
    return np.sort(np.stack([z, roots[0], roots[1], o], axis=-1), axis=-1)


def interval_integrals(t: np.ndarray, q: np.ndarray, qd: np.ndarray, coulomb_eps: float | None = None,
                       qdd_start: np.ndarray | None = None) -> np.ndarray:
    """Per control interval and joint: ``int qd^2 dt``, the Coulomb integral and ``q_k+1 - q_k``.

    Parameters
    ----------
    t : numpy.ndarray, shape (K+1,)
        Control instants, s.
    q, qd : numpy.ndarray, shape (K+1, n)
        Joint positions and rates at those instants.
    coulomb_eps : float or None
        None: the Coulomb integral is ``int |qd| dt``; else ``int qd tanh(qd / eps) dt``.
    qdd_start : numpy.ndarray, shape (K, n), optional
        The acceleration at the start of each interval: ``int qd^2 dt`` on the quartic that also
        matches it (the Coulomb integral stays on the cubic).

    Returns
    -------
    numpy.ndarray, shape (K, 3, n)
        Column 0 (rad^2/s), 1 (rad), 2 (rad) multiply ``Fv``, ``Fs`` and ``Fo`` into work, J.
    """
    t, q, qd = np.asarray(t, float), np.asarray(q, float), np.asarray(qd, float)
    K = len(t) - 1
    out = np.zeros((max(K, 0), 3, q.shape[1]))
    if K < 1:
        return out
    h = np.diff(t)[:, None]
    q0, q1, v0, v1 = q[:-1], q[1:], qd[:-1], qd[1:]
    with np.errstate(invalid="ignore", over="ignore"):
        A, B, C = _rate_coefficients(q0, q1, v0, v1, h)
        if qdd_start is None:
            out[:, 0] = h * (A * A / 5 + A * B / 2 + (B * B + 2 * A * C) / 3 + B * C + C * C)
        else:
            # q + c s^2 (1 - s)^2 matches qdd at s = 0 (the bump keeps both ends' q and qd): c = (h^2 a0 - h^2 B) / 2
            c = h * (np.asarray(qdd_start, float) - B / h) / 2
            x, w = np.polynomial.legendre.leggauss(4)   # the rate is a cubic: its square is exact at 4 nodes
            sg = (x + 1) / 2
            v = A[..., None] * sg**2 + B[..., None] * sg + C[..., None] + c[..., None] * (2 * sg - 6 * sg**2 + 4 * sg**3)
            out[:, 0] = h * (v * v * w / 2).sum(axis=-1)
        s = _breakpoints(A, B, C)
        qs = _hermite(q0[..., None], q1[..., None], v0[..., None], v1[..., None], h[..., None], s)
        out[:, 1] = np.abs(np.diff(qs, axis=-1)).sum(axis=-1)
        if coulomb_eps is not None:
            out[:, 1] -= h * _tanh_correction(A, B, C, s, float(coulomb_eps))
        out[:, 2] = q1 - q0
    return out


def _tanh_correction(A: np.ndarray, B: np.ndarray, C: np.ndarray, s: np.ndarray, eps: float) -> np.ndarray:
    """``int_0^1 (|qd| - qd tanh(qd / eps)) ds`` by Gauss-Legendre on each monotone piece, shape (K, n)."""
    x, w = np.polynomial.legendre.leggauss(GAUSS_NODES)
    total = np.zeros_like(A)
    for p in range(3):
        a, b = s[..., p], s[..., p + 1]
        nodes = a[..., None] + (b - a)[..., None] * (x + 1) / 2   # (K, n, G)
        v = A[..., None] * nodes**2 + B[..., None] * nodes + C[..., None]
        f = np.abs(v) - v * regularised_sign(v, eps)
        total += (b - a) / 2 * (f * w).sum(axis=-1)
    return total


def dissipated_work(t: np.ndarray, q: np.ndarray, qd: np.ndarray, friction: JointFriction) -> np.ndarray:
    """Work the friction takes out over each control interval, J, shape (K,) (see the module notes)."""
    I = interval_integrals(t, q, qd, friction.coulomb_eps)
    coef = np.stack([friction.viscous, friction.coulomb, friction.offset])   # (3, n)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.einsum("kcj,cj->k", I, coef)


#: Simulators that integrate the regularised Coulomb law ``Fs tanh(qd / COULOMB_EPS)``: the reference
#: (DOPRI5, its tighter run, CVODES) and the lock-step twins of the smooth schemes
#: (:func:`xval.harness.lockstep.run_lockstep`); every other run (engines, semi-implicit twins) the exact law.
REGULARISED_RUNS = ("reference", "reference-tight", "cvodes")
REGULARISED_SCHEMES = ("rk4", "rk2", "implicit-euler", "implicit-euler-half-steps")


def coulomb_eps_of(simulator: str, scheme: str | None = None) -> float | None:
    """The Coulomb law a run integrated: :data:`xval.harness.defaults.COULOMB_EPS` (regularised) or None (exact).

    ``simulator`` is the run's name; ``scheme`` a lock-step twin's scheme (its ``info["integrator"]``),
    else read from a twin's name ``lockstep-<scheme>``.
    """
    from xval.harness.defaults import COULOMB_EPS

    if simulator in REGULARISED_RUNS:
        return COULOMB_EPS
    if simulator.startswith("lockstep-"):
        return COULOMB_EPS if (scheme or simulator.removeprefix("lockstep-")) in REGULARISED_SCHEMES else None
    return None


def coulomb_reversals(qd: np.ndarray, friction: JointFriction | None) -> np.ndarray:
    """Per control interval: does a joint with Coulomb friction change its sign of ``qd`` (start, stop, reverse)?

    There ``qdd`` jumps by ``2 Fs / M`` inside the interval (the regularised law: within ``~eps / |qdd|``),
    and the cubic interpolant of the end samples misses the kink: :func:`dissipated_work` is then
    O(h^2) instead of O(h^4).  Shape (K,), bool; all False without Coulomb friction.
    """
    qd = np.asarray(qd, float)
    K = max(qd.shape[0] - 1, 0)
    if friction is None or not np.any(friction.coulomb) or K == 0:
        return np.zeros(K, bool)
    s = np.sign(qd[:, friction.coulomb != 0])
    return np.any(s[1:] != s[:-1], axis=1)
