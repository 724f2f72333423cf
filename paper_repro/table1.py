"""The paper's Table 1 and Table 2 recomputed from its state graph: Q by value iteration of
eq. 3 (eta = 0.8, reward 100 into GP, GP terminal) and by sampled eq. 2 with alpha = 1,
checked for equality against the printed table; the next best views with our tie rule
against Table 2; the worked route; and the discount ablation (eta = 0, 0.1, ..., 1).

    python paper_repro/table1.py [--small] [--out DIR]

Writes table1.md, table1.json and table1_eta.png to paper_repro/results/ (or DIR). The
computation takes seconds: `--small` (the quick run of `xrayjax repro --small`) runs the
same and writes the same files.
"""

import argparse
import json
import pathlib
import sys
import time

import jax
import numpy as np

import xrayjax
from xrayjax import active, plot

RESULTS = pathlib.Path(__file__).resolve().parent / "results"
ORDER = ("DE1", "D1", "DE2", "D2", "ND", "GP")  # Table 1's rows and columns
DISCOUNT = 0.8
DISCOUNTS = np.arange(11) / 10  # eta = 0, 0.1, ..., 1 (8 / 10 is the float 0.8)
EQ2_SEED, EQ2_EPISODES, EQ2_STEPS = 0, 400, 20


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def markdown_q(q: np.ndarray) -> list[str]:
    lines = ["| s \\ s' | " + " | ".join(ORDER) + " |", "|---" * (len(ORDER) + 1) + "|"]
    for i, s in enumerate(ORDER):
        lines.append(f"| {s} | " + " | ".join(f"{v:g}" for v in q[i]) + " |")
    return lines


def compute() -> dict:
    q = np.asarray(active.paper_q(DISCOUNT))
    paper = active.PAPER_TABLE1
    transitions, rewards, allowed, terminal = active.paper_mdp()
    sampled = active.q_learning(
        jax.random.key(EQ2_SEED),
        transitions,
        rewards,
        DISCOUNT,
        allowed=allowed,
        terminal=terminal,
        alpha=1.0,
        episodes=EQ2_EPISODES,
        steps=EQ2_STEPS,
    )
    q_eq2 = np.asarray(active.normalized_q(sampled.q))
    policy = active.paper_policy(q)
    route_states, route_rotations = active.paper_route(q, "DE1")
    q_eta, next_eta = (np.asarray(a) for a in active.discount_ablation(DISCOUNTS))
    routes = []
    for k in range(len(DISCOUNTS)):
        try:
            states, rotations = active.paper_route(q_eta[k], "DE1")
            routes.append({"states": list(states), "rotations_deg": list(rotations)})
        except ValueError:
            routes.append(None)
    return {
        "states": list(ORDER),
        "edges": [list(e) for e in active.PAPER_EDGES],
        "reward_matrix": np.asarray(active.paper_reward_matrix()).tolist(),
        "discount": DISCOUNT,
        "dtype": str(q.dtype),
        "table1": {
            "computed": q.tolist(),
            "paper": paper.tolist(),
            "array_equal": bool(np.array_equal(q, paper)),
            "max_abs_difference": float(np.max(np.abs(q - paper))),
        },
        "eq2_alpha1": {
            "seed": EQ2_SEED,
            "episodes": EQ2_EPISODES,
            "steps": EQ2_STEPS,
            "computed": q_eq2.tolist(),
            "array_equal": bool(np.array_equal(q_eq2, paper)),
        },
        "policy": {s: {"next_state": n, "rotation_deg": r} for s, (n, r) in policy.items()},
        "table2": active.PAPER_TABLE2,
        "policy_equals_table2": {s: r for s, (_, r) in policy.items()} == active.PAPER_TABLE2,
        "ranked": {
            s: [{"rotation_deg": r, "next_state": n} for r, n in moves]
            for s, moves in active.paper_rotations_ranked(q).items()
        },
        "route": {"states": list(route_states), "rotations_deg": list(route_rotations)},
        "ablation": {
            "discounts": DISCOUNTS.tolist(),
            "q": q_eta.tolist(),
            "next_state": [[ORDER[int(j)] for j in row] for row in next_eta],
            "route_from_DE1": routes,
        },
    }


def route_text(route) -> str:
    if route is None:
        return "cycles, never reaches GP"
    parts = [route["states"][0]]
    for rotation, state in zip(route["rotations_deg"], route["states"][1:], strict=True):
        parts.append(f"-({rotation:+g})-> {state}")
    return " ".join(parts)


def write_markdown(report: dict, path: pathlib.Path) -> None:
    t1, eq2 = report["table1"], report["eq2_alpha1"]
    lines = [
        "# Table 1 and Table 2 recomputed from the paper's state graph",
        "",
        "The state graph: the moves s -> s' with a non-zero entry in Table 1 (with rewards only "
        "on entering GP, the only edge set the table allows), plus GP -> GP; reward 100 for a "
        "move into GP, 0 for any other; GP terminal; Q from zero. Q in percent of its largest "
        f"entry, as the paper prints it ({report['dtype']}).",
        "",
        f"## Table 1, computed (value iteration of eq. 3, eta = {report['discount']:g})",
        "",
        *markdown_q(np.asarray(t1["computed"])),
        "",
        "## Table 1, as printed in the paper",
        "",
        *markdown_q(np.asarray(t1["paper"])),
        "",
        f"Equal (`np.array_equal`): **{t1['array_equal']}** (largest difference "
        f"{t1['max_abs_difference']:g}).",
        "",
        f"Eq. 2 with alpha = 1 from sampled episodes (`q_learning`, seed {eq2['seed']}, "
        f"{eq2['episodes']} episodes of up to {eq2['steps']} uniformly drawn moves): equal to "
        f"the printed table: **{eq2['array_equal']}**.",
        "",
        "## Next best views (Table 1's max column) and Table 2",
        "",
        "Ties between equal Q entries are broken by our rule (the paper does not state one): "
        "the smallest absolute stage rotation, the rotation of s -> s' being gamma(s') - "
        "gamma(s) with D1 = 120, DE1 = 150, GP = 180, DE2 = 210, D2 = 240 degrees; ND, which "
        "has no angle, is placed at 120 (our rule: Table 2's ND -> GP, +60, is then such a "
        "difference).",
        "",
        "| state | next state | rotation (deg) | Table 2 (deg) | moves ranked (rotation, next state) |",
        "|---|---|---|---|---|",
    ]
    for s, p in report["policy"].items():
        ranked = ", ".join(f"{m['rotation_deg']:+g} {m['next_state']}" for m in report["ranked"][s])
        lines.append(
            f"| {s} | {p['next_state']} | {p['rotation_deg']:+g} | "
            f"{report['table2'][s]:+g} | {ranked} |"
        )
    lines += [
        "",
        f"Policy equals Table 2: **{report['policy_equals_table2']}**. A rotation of 0 "
        "(ND -> D1 and ND -> ND under our ND rule) returns to a stage position already seen, "
        "which the inspection loop skips.",
        "",
        f"The worked route from DE1: {route_text(report['route'])} (the paper's example: "
        "DE1 -(-30)-> D1 -(+60)-> GP).",
        "",
        "## The discount eta",
        "",
        "Q(s, s') = 100 for a move into GP and 100 eta^k for a move whose shortest path to GP "
        "needs k further moves (k = 1: DE1 -> D1; k = 2: D1 -> DE1); next state (rotation) "
        "of each state with the same tie rule; eta = 1 is allowed because GP is terminal.",
        "",
        "| eta | Q(D1, GP) | Q(DE1, D1) | Q(D1, DE1) | DE1 | D1 | DE2 | D2 | ND | route from DE1 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    ab = report["ablation"]
    index = {s: i for i, s in enumerate(ORDER)}
    for k, eta in enumerate(ab["discounts"]):
        q = np.asarray(ab["q"][k])
        cells = [
            f"{q[index[a], index[b]]:.4g}" for a, b in (("D1", "GP"), ("DE1", "D1"), ("D1", "DE1"))
        ]
        moves = []
        for s in ORDER[:5]:
            n = ab["next_state"][k][index[s]]
            moves.append(f"{n} ({active.paper_rotation(s, n):+g})")
        lines.append(
            f"| {eta:g} | "
            + " | ".join(cells + moves)
            + f" | {route_text(ab['route_from_DE1'][k])} |"
        )
    lines += [
        "",
        "For every eta < 1 the next best views are Table 2's (at eta = 0 only the moves into GP "
        "have value and the tie rule picks the nearest state); at eta = 1 every move is worth "
        "100 and the smallest rotation sends D1 back to DE1 and D2 to DE2: it is the discount "
        "that makes the shortest route to GP the best.",
        "",
    ]
    path.write_text("\n".join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--small", action="store_true", help="the quick run (the same: the run is small)"
    )
    parser.add_argument(
        "--out", type=pathlib.Path, default=RESULTS, help="output folder (default: results/)"
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    # float64 for this run only (the equality also holds in float32).
    with jax.enable_x64(True):
        report = {"package_versions": xrayjax.package_versions()} | compute()
        q, next_state = active.discount_ablation(DISCOUNTS)
    (args.out / "table1.json").write_text(json.dumps(report, indent=1))
    write_markdown(report, args.out / "table1.md")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plot.discount_ablation_figure(
        DISCOUNTS, q, next_state, title="The paper's Table 1 against the discount eta"
    )
    fig.savefig(args.out / "table1_eta.png", dpi=100)
    plt.close(fig)
    log(f"wrote {args.out / 'table1.md'}")
    ok = report["table1"]["array_equal"] and report["policy_equals_table2"]
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
