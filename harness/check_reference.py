"""The static check's states and the symbolic reference at them, whole and as each engine can hold it.

:func:`states` draws the seeded random states; :func:`symbolic_reference`
evaluates the compiled model there (``M``, ``G``, ``C qd`` and the energies,
with the scales the figures are measured against); :func:`engine_reference`
takes out what an engine's queries never hold, naming each term it leaves out.
"""

from __future__ import annotations

import numpy as np

from xval.harness.engines.ledger import CANNOT, unrepresented
from xval.symbolic.description import RobotDescription
from xval.symbolic.model import CompiledModel


def states(n: int, n_states: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The check's states: ``Q`` uniform in [-pi, pi], ``QD`` ~ N(0, 1), each (n_states, n)."""
    rng = np.random.default_rng(seed)
    Q = rng.uniform(-np.pi, np.pi, (n_states, n))
    QD = rng.standard_normal((n_states, n))
    return Q, QD


def symbolic_reference(model: CompiledModel, Q: np.ndarray, QD: np.ndarray) -> dict[str, np.ndarray]:
    """The compiled model's ``M``, ``G``, ``Cqd``, ``E`` (T, U) at the states, and ``Cqd_scale``, ``G_scale`` per state.

    ``C qd`` is ``bias(q, qd) - bias(q, 0)``, the difference of two queries,
    so its scale is ``max(|C qd|, |bias|, |G|)``.
    """
    F = model.biases(Q, QD)
    G = model.biases(Q, np.zeros_like(QD))
    ref = {
        "M": model.mass_matrices(Q),
        "G": G,
        "Cqd": F - G,
        "Cqd_scale": np.max(np.abs(np.concatenate([F - G, F, G], axis=1)), axis=1),
        "E": model.energies(Q, QD)[:, :2],
    }
    # A robot whose C qd or G vanishes identically (a rotor about the gravity axis) leaves roundoff
    # against an exact 0: both are measured against at least the torque that gives the joints
    # max(1, qd^2) rad/s^2, max|M(q)| * max(1, max|qd|^2), a floor far below any real term.
    floor = np.abs(ref["M"]).reshape(len(Q), -1).max(axis=1) * np.maximum(1.0, np.abs(QD).max(axis=1) ** 2)
    ref["Cqd_scale"] = np.maximum(ref["Cqd_scale"], floor)
    ref["G_scale"] = np.maximum(np.abs(G).max(axis=1), floor)
    return ref


def engine_reference(name: str, desc: RobotDescription, ref: dict[str, np.ndarray], QD: np.ndarray) -> tuple[dict[str, np.ndarray], list[str]]:
    """The symbolic reference as ``name`` can hold it, and a note per term left out.

    No engine's bias holds Coulomb friction or its offset (each applies them inside its step, as a
    constraint, an impulse or a motor, or not at all), so ``C qd`` is compared without ``Fs sign(qd)``
    and ``G`` without the offset.  A term the ledger says the engine cannot represent (armature in an
    engine without rotor inertia) is taken out of ``M`` and ``T`` and named, so the rest is still
    checked exactly and the missing term is reported as such, never as a mismatch.
    """
    out = dict(ref)
    notes: list[str] = []
    fs, off, arm = desc.coulomb_values(), desc.coulomb_offset_values(), desc.armature_values()
    if np.any(fs) or np.any(off):
        out["Cqd"] = ref["Cqd"] - fs[None, :] * np.sign(QD)
        out["G"] = ref["G"] - off[None, :]
    for u in unrepresented(name, desc):
        if u.term == "armature" and u.verdict == CANNOT:
            out["M"] = ref["M"] - np.diag(arm)[None, :, :]
            E = ref["E"].copy()
            E[:, 0] -= 0.5 * (arm[None, :] * QD[: len(E)] ** 2).sum(axis=1)
            out["E"] = E
        notes.append(f"{name}: {u.term} on {', '.join(u.joints)} (up to {u.largest:.3g}): {u.verdict}; {u.why}"
                     + ("; M and T compared without it" if u.term == "armature" and u.verdict == CANNOT else ""))
    return out, notes
