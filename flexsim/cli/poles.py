"""``flexsim poles SCENARIO``: closed-loop poles of the assembled linear loop beside the exact ones."""

from __future__ import annotations

import numpy as np

from flexsim.studies import poles as loop
from flexsim.files import scenario
from flexsim.cli.common import parse_assignments, print_json


def add_parser(sub) -> None:
    p = sub.add_parser("poles", help="closed-loop poles [rad/s] of a scenario's linear loop, beside the exact ones")
    p.add_argument("scenario", help="scenario file (TOML), e.g. scenarios/liu2016_force_regulation.toml")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario key or model parameter")
    p.add_argument("--count", type=int, default=12, help="rows in the table (default 12)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    sc = scenario.load(args.scenario, parse_assignments(args.set))
    data = loop.loop_poles(sc)
    if args.json:
        print_json(data)
        return 0
    print(f"scenario {sc.name}: controller {data['controller'] or 'none'}, {data['elements']} elements"
          + (f", compensator {data.get('compensator_modes')} modes" if data.get("compensator_modes") else ""))
    exact = data["exact_poles"] or []
    print(f"{'#':>3}  {'FE loop [rad/s]':>30}  {'exact (eq. 56) [rad/s]':>30}  {'rel. diff':>9}")
    for i, (re, im) in enumerate(data["poles"][: args.count]):
        line = f"{i + 1:>3}  {re:>14.6f} {im:>+14.6f}j"
        if i < len(exact):
            ex = complex(*exact[i])
            line += f"  {ex.real:>14.6f} {ex.imag:>+14.6f}j  {abs(complex(re, im) - ex) / abs(ex):>9.2e}"
        print(line)
    if data["hidden_poles"]:
        hp = np.array([complex(*z) for z in data["hidden_poles"]])
        print("hidden undamped poles (plant-compensator cancellation), |imag| [rad/s]: "
              + ", ".join(f"{abs(z.imag):.4g}" for z in hp[hp.imag > 0][:6]) + (" ..." if np.sum(hp.imag > 0) > 6 else ""))
    return 0
