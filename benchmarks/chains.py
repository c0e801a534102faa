"""Generated serial chains for the scaling benchmarks (2 to 12 revolute joints).

``chain_toml(n)`` is a description with general inertias (full tensors from
random principal moments that satisfy the triangle inequality, rotated at
random), nonzero ``a`` and ``d``, twists alternating 0 and pi/2 and viscous
friction: no zero pattern, so the derivation meets the general structure.
Seeded by ``n``: the same ``n`` gives the same file.
"""

from __future__ import annotations

from pathlib import Path


def chain_toml(n: int) -> str:
    """An n-joint revolute chain: alpha alternates 0 and pi/2, a and d nonzero; general inertias."""
    import numpy as np

    rng = np.random.default_rng(100 + n)
    lines = [
        'schema = "xval.robot/1"',
        "[robot]",
        f'name = "chain{n}"',
        "gravity = [0.0, 0.0, -9.81]",
        f"op = [{', '.join(['0.0'] * 2 * n)}]",
        f"actuated = {list(range(1, n + 1))}",
        "[parameters]",
    ]
    for k in range(n):
        lines += [
            "[[joints]]",
            f'name = "j{k + 1}"',
            'type = "revolute"',
            f"a = {0.1 + 0.05 * k!r}",
            f"d = {0.05 + 0.02 * k!r}",
            f'alpha = "{"0" if k % 2 == 0 else "pi/2"}"',
            "friction = 0.05",
        ]
    for k in range(n):
        p1, p2 = rng.uniform(0.01, 0.05, 2)
        p3 = rng.uniform(abs(p1 - p2) + 1e-3, p1 + p2 - 1e-3)
        Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
        Q = Q * np.sign(np.diag(R))
        J = Q @ np.diag([p1, p2, p3]) @ Q.T
        J = (J + J.T) / 2
        rows = ", ".join("[" + ", ".join(repr(float(J[i, c])) for c in range(3)) + "]" for i in range(3))
        com = ", ".join(repr(float(c)) for c in rng.uniform(-0.1, 0.1, 3))
        lines += ["[[links]]", f'name = "b{k + 1}"', f"mass = {float(rng.uniform(0.5, 3.0))!r}", f"com = [{com}]", f"inertia = [{rows}]"]
    return "\n".join(lines) + "\n"


def write_chain(n: int, folder: Path) -> Path:
    """Write ``chain<n>.toml`` into ``folder`` and return its path."""
    path = Path(folder) / f"chain{n}.toml"
    path.write_text(chain_toml(n))
    return path
