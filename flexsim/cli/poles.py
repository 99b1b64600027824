"""``flexsim poles SCENARIO``: poles of the scenario's linear loop, beside the exact ones where known.

What it can do depends on the scenario (:func:`scope`):

* a Liu force-control scenario (constrained arm, one of Liu's controllers):
  the closed-loop poles beside the roots of Liu (2016), eq. 56;
* another controller that closes a linear loop: its closed-loop poles (no
  exact column: no exact solution is known);
* no controller: the open-loop plant's poles (its undamped modes, ±jω);
* a controller that runs only on the nonlinear arm (Damaren's feed-forward and
  μ-tip PD, on the exudyn backend or the custom backend's nonlinear two-link
  arm): no linear loop exists, so it says so and shows the plant's poles about
  its linearization instead.
"""

from __future__ import annotations

import numpy as np

from flexsim.cli.common import parse_assignments, print_json
from flexsim.files import scenario
from flexsim.studies import poles as loop


def add_parser(sub) -> None:
    p = sub.add_parser("poles", help="closed-loop poles [rad/s] of a scenario's linear loop, beside the exact ones")
    p.add_argument("scenario", help="scenario file (TOML), e.g. scenarios/liu2016_force_regulation.toml")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario key or model parameter")
    p.add_argument("--count", type=int, default=12, help="rows in the table (default 12)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def scope(controller: str, closed: str, exact: bool, unavailable: str = "") -> tuple[str, str]:
    """What the table shows for a scenario: (kind, one-line explanation).

    Parameters
    ----------
    controller
        The scenario's controller name ("" for none).
    closed
        The controller the linear loop was closed with ("" when none was).
    exact
        Whether exact poles (Liu eq. 56) are known.
    unavailable
        Why Liu's exact poles cannot be computed for the scenario's values ("" when they can or do not apply).
    """
    if not controller:
        return "open_loop", "open loop (no controller): the plant's poles, its undamped modes at ±jω"
    if not closed:
        return "not_linear", (f"controller {controller!r} runs only on the nonlinear arm (exudyn, or the custom backend's "
                              "nonlinear two-link arm), so "
                              "there is no linear loop to take poles of; shown: the plant's poles about "
                              "its linearization (flexsim run simulates the loop itself)")
    if exact:
        return "liu", f"closed loop with {controller!r}, beside the exact poles (roots of Liu 2016, eq. 56)"
    if unavailable:
        return "closed_loop", f"closed loop with {controller!r}; no exact column: {unavailable}"
    return "closed_loop", f"closed loop with {controller!r} (no exact solution is known for it)"


def _complex(pairs) -> np.ndarray:
    return np.array([complex(*z) for z in pairs], dtype=complex)


def run(args) -> int:
    sc = scenario.load(args.scenario, parse_assignments(args.set))
    data = loop.loop_poles(sc)
    kind, text = scope(str((sc.controller or {}).get("name", "")), data["controller"], data["exact_poles"] is not None,
                       data.get("exact_unavailable", ""))
    if args.json:  # the JSON keeps the keys of tests/golden; the scope is said in the text
        print_json(data)
        return 0
    print(f"scenario {sc.name}: {data['elements']} elements"
          + (f", compensator {data.get('compensator_modes')} modes" if data.get("compensator_modes") else ""))
    print(text)
    if kind in ("open_loop", "not_linear"):
        poles = loop.sort_poles(np.concatenate([_complex(data["poles"]), _complex(data["hidden_poles"])]))
        poles = poles[poles.imag >= 0]
        print(f"{'#':>3}  {'plant pole [rad/s]':>30}  {'f [Hz]':>10}")
        for i, z in enumerate(poles[: args.count]):
            print(f"{i + 1:>3}  {z.real:>14.6f} {z.imag:>+14.6f}j  {abs(z.imag) / (2 * np.pi):>10.4f}")
        return 0
    exact = data["exact_poles"] or []
    header = f"{'#':>3}  {'FE loop [rad/s]':>30}"
    print(header + (f"  {'exact (eq. 56) [rad/s]':>30}  {'rel. diff':>9}" if exact else ""))
    for i, (re, im) in enumerate(data["poles"][: args.count]):
        line = f"{i + 1:>3}  {re:>14.6f} {im:>+14.6f}j"
        if i < len(exact):
            ex = complex(*exact[i])
            line += f"  {ex.real:>14.6f} {ex.imag:>+14.6f}j  {abs(complex(re, im) - ex) / abs(ex):>9.2e}"
        print(line)
    if data["hidden_poles"]:
        hp = _complex(data["hidden_poles"])
        reason = ("plant-compensator cancellation: neither λ_d excites nor λ shows them" if data.get("compensator_modes")
                  else "undamped modes the loop does not damp")
        print(f"hidden undamped poles ({reason}), |imag| [rad/s]: "
              + ", ".join(f"{abs(z.imag):.4g}" for z in hp[hp.imag > 0][:6]) + (" ..." if np.sum(hp.imag > 0) > 6 else ""))
    return 0
