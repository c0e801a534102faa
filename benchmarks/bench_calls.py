"""Per-call and batch evaluation from Python: xval's compiled model beside Pinocchio, in one process.

Run from the repository root::

    python benchmarks/bench_calls.py [--rounds 15] [--calls 1000] [--batch 10000] [--batch-rounds 9]

Robots: the SCARA pendulum (the committed URDF), the PUMA 560 and the
7-joint arm (URDFs written by ``xval.harness.export.write_urdf`` into a temporary
folder).  Quantities and their Pinocchio peers:

* forward dynamics ``forward_dynamics``  vs ``pin.aba``;
* mass matrix      ``mass_matrix``       vs ``pin.crba``;
* bias forces      ``bias``              vs ``pin.nonLinearEffects``;
* inverse dynamics ``inverse_dynamics``  vs ``pin.rnea``.

Per call: ``--rounds`` interleaved rounds (every contender in turn, each
timing ``--calls`` calls at one fixed state); the figure is the median over
rounds of the time per call, and the ratio is xval / Pinocchio (goal: <= 0.5).
Batch: one xval call on ``--batch`` random states against a Python loop of
Pinocchio over the same states, per state, median over ``--batch-rounds``
interleaved rounds; the ratio is Pinocchio loop / xval batch (goal: >= 30),
for the exact batch (the default: bit-identical to one-state calls) and for
``fast=True`` (libmvec's vector sin/cos).
The models are derived into a temporary cache (cold builds, not timed here).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.machine import machine_lines  # noqa: E402

ROBOTS = {
    "SCARA pendulum (4)": ("scara_pendulum.toml", ROOT / "urdf" / "scara_pendulum" / "scara_pendulum.urdf"),
    "PUMA 560 (6)": ("industrial_6r.toml", None),
    "7-joint arm (7)": ("arm7.toml", None),
}
PEERS = {"forward dynamics": "aba", "mass matrix": "crba", "bias forces": "nonLinearEffects", "inverse dynamics": "rnea"}


def pin_configuration(pm, q: np.ndarray) -> np.ndarray:
    """Pinocchio's configuration of the joint angles ``q`` ((cos, sin) for continuous joints)."""
    out = np.zeros(pm.nq)
    for j in range(1, pm.njoints):
        joint = pm.joints[j]
        qi = q[joint.idx_v]
        if joint.nq == 2:
            out[joint.idx_q : joint.idx_q + 2] = np.cos(qi), np.sin(qi)
        else:
            out[joint.idx_q] = qi
    return out


def per_call(fn, calls: int) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls


def contenders(m, pin, pm, pd, q, qd, qdd, tau):
    """Per-call contenders by quantity: (xval, xval with out=, Pinocchio)."""
    qp = pin_configuration(pm, q)
    n = m.n
    o_v, o_m = np.empty(n), np.empty((n, n))
    return {
        "forward dynamics": (lambda: m.forward_dynamics(q, qd, tau), lambda: m.forward_dynamics(q, qd, tau, out=o_v), lambda: pin.aba(pm, pd, qp, qd, tau)),
        "mass matrix": (lambda: m.mass_matrix(q), lambda: m.mass_matrix(q, out=o_m), lambda: pin.crba(pm, pd, qp)),
        "bias forces": (lambda: m.bias(q, qd), lambda: m.bias(q, qd, out=o_v), lambda: pin.nonLinearEffects(pm, pd, qp, qd)),
        "inverse dynamics": (lambda: m.inverse_dynamics(q, qd, qdd), lambda: m.inverse_dynamics(q, qd, qdd, out=o_v), lambda: pin.rnea(pm, pd, qp, qd, qdd)),
    }


def batch_contenders(m, pin, pm, pd, Q, QD, QDD, TAU):
    """Batch contenders by quantity: (xval exact, xval fast=True, Pinocchio loop)."""
    QP = np.array([pin_configuration(pm, q) for q in Q])
    return {
        "forward dynamics": (lambda: m.forward_dynamics_many(Q, QD, TAU), lambda: m.forward_dynamics_many(Q, QD, TAU, fast=True),
                             lambda: [pin.aba(pm, pd, a, b, c) for a, b, c in zip(QP, QD, TAU)]),
        "mass matrix": (lambda: m.mass_matrices(Q), lambda: m.mass_matrices(Q, fast=True), lambda: [pin.crba(pm, pd, a) for a in QP]),
        "bias forces": (lambda: m.biases(Q, QD), lambda: m.biases(Q, QD, fast=True),
                        lambda: [pin.nonLinearEffects(pm, pd, a, b) for a, b in zip(QP, QD)]),
        "inverse dynamics": (lambda: m.inverse_dynamics_many(Q, QD, QDD), lambda: m.inverse_dynamics_many(Q, QD, QDD, fast=True),
                             lambda: [pin.rnea(pm, pd, a, b, c) for a, b, c in zip(QP, QD, QDD)]),
    }


def check_agreement(m, pin, pm, pd, q, qd, qdd, tau) -> float:
    """Largest relative difference between xval and Pinocchio over the four quantities (same robot?)."""
    qp = pin_configuration(pm, q)
    pairs = [
        (m.forward_dynamics(q, qd, tau), pin.aba(pm, pd, qp, qd, tau)),
        (m.mass_matrix(q), np.triu(pin.crba(pm, pd, qp)) + np.triu(pin.crba(pm, pd, qp), 1).T),
        (m.bias(q, qd), pin.nonLinearEffects(pm, pd, qp, qd)),
        (m.inverse_dynamics(q, qd, qdd), pin.rnea(pm, pd, qp, qd, qdd)),
    ]
    return max(float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)) for a, b in pairs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--calls", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=10000)
    ap.add_argument("--batch-rounds", type=int, default=9)
    args = ap.parse_args()
    import pinocchio as pin

    from xval.harness.export import write_urdf
    from xval.symbolic.description import load_description
    from xval.symbolic.model import ROBOTS as DESCRIPTIONS
    from xval.symbolic.model import load_model

    print("\n".join(machine_lines()))
    print(f"pinocchio {metadata.version('pin')}; rounds {args.rounds} x {args.calls} calls; batch {args.batch} states x {args.batch_rounds} rounds")
    with tempfile.TemporaryDirectory(prefix="xval-bench-calls-") as tmp:
        os.environ["XVAL_CACHE_DIR"] = str(Path(tmp) / "cache")
        rows: list[tuple] = []
        for label, (toml, urdf) in ROBOTS.items():
            desc = load_description(DESCRIPTIONS / toml)
            if urdf is None:
                urdf = Path(tmp) / f"{desc.name}.urdf"
                urdf.write_text(write_urdf(desc))
            m = load_model(DESCRIPTIONS / toml)
            pm = pin.buildModelFromUrdf(str(urdf))
            pm.gravity.linear = desc.gravity_values()
            pd = pm.createData()
            rng = np.random.default_rng(1)
            q, qd, qdd, tau = rng.uniform(-1, 1, (4, m.n))
            agree = check_agreement(m, pin, pm, pd, q, qd, qdd, tau)
            single = {k: ([], [], []) for k in PEERS}
            cont = contenders(m, pin, pm, pd, q, qd, qdd, tau)
            for _ in range(args.rounds):
                for k, fns in cont.items():
                    for store, fn in zip(single[k], fns):
                        store.append(per_call(fn, args.calls))
            Q, QD, QDD, TAU = rng.uniform(-np.pi, np.pi, (4, args.batch, m.n))
            batch = {k: ([], [], []) for k in PEERS}
            bc = batch_contenders(m, pin, pm, pd, Q, QD, QDD, TAU)
            for _ in range(args.batch_rounds):
                for k, fns in bc.items():
                    for store, fn in zip(batch[k], fns):
                        store.append(per_call(fn, 1) / args.batch)
            for k in PEERS:
                x, xo, p = (statistics.median(v) for v in single[k])
                bx, bf, bp = (statistics.median(v) for v in batch[k])
                rows.append((label, k, x, xo, p, x / p, bx, bf, bp, bp / bx, bp / bf))
            vk = m.meta.get("vector_kernels", {})
            print(f"{label}: backend {m.backend} ({m.meta.get('entry_points')}); vector kernels {vk.get('used') or 'none'} "
                  f"x{vk.get('lanes')} for {', '.join(vk.get('used_functions', [])) or '-'}, fast trigonometry {'libmvec' if vk.get('fast') else 'none'}; "
                  f"xval vs Pinocchio max relative difference {agree:.1e}")
    print()
    head = (f"{'robot':<20} {'quantity':<17} {'xval us':>8} {'out= us':>8} {'pin us':>8} {'ratio':>6}   "
            f"{'exact us/st':>11} {'fast us/st':>10} {'pin loop':>9} {'exact x':>8} {'fast x':>7}")
    print(head)
    print("-" * len(head))
    for label, k, x, xo, p, r, bx, bf, bp, s, sf in rows:
        print(f"{label:<20} {k + ' (' + PEERS[k] + ')':<17.17} {x * 1e6:8.3f} {xo * 1e6:8.3f} {p * 1e6:8.3f} {r:6.2f}   "
              f"{bx * 1e6:11.4f} {bf * 1e6:10.4f} {bp * 1e6:9.3f} {s:8.1f} {sf:7.1f}")
    worst_ratio = max(r[5] for r in rows)
    print(f"\nper call: worst xval / Pinocchio = {worst_ratio:.2f} (goal <= 0.5); batch: smallest speed-up over a Pinocchio loop "
          f"= {min(r[9] for r in rows):.1f}x exact (bit-identical to one-state calls), {min(r[10] for r in rows):.1f}x fast=True "
          f"(libmvec sin/cos) (goal >= 30)")


if __name__ == "__main__":
    main()
