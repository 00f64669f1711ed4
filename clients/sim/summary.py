"""The one-line summary of a closed loop's trace, as `hopeplan simulate`, `sumo` and
`compare` print it."""

from __future__ import annotations

from typing import Any


def _num(x: float | None, width: int, digits: int) -> str:
    return f"{'-':>{width}}" if x is None else f"{x:>{width}.{digits}f}"


def summary_line(trace: dict[str, Any]) -> str:
    """One row under HEADER; a figure that a run has none of (no vehicle, no plan) is `-`."""
    s = trace["summary"]
    return (
        f"{trace['scenario']:<19} {trace['planner']:<14} "
        f"{'yes' if s['collision'] else 'no':<9} {_num(s['min_gap'], 7, 2)} "
        f"{_num(s['min_a'], 6, 2)} {_num(s['jerk_cost'], 9, 1)} {s['interventions']:>5} "
        f"{s['fallbacks']:>5} {_num(s['mean_v'], 6, 2)} {_num(s['plan_ms_p50'], 7, 2)}"
    )


def crossing_line(trace: dict[str, Any]) -> str | None:
    """One line on a run's crossings (when it had any): when the ego left each zone and
    whether it shared one with crossing traffic."""
    s = trace["summary"]
    if "crossed" not in s:
        return None
    crossed = ", ".join(
        f"{cid} {'not crossed' if t is None else f'crossed at {t:.2f} s'}"
        for cid, t in s["crossed"].items()
    )
    conflict = f"at {s['zone_conflict_t']:.2f} s" if s["zone_conflict"] else "none"
    return f"crossings: {crossed}; zone conflict: {conflict}"


def notes(trace: dict[str, Any]) -> list[str]:
    """What a reader of the summary must know besides it: where the planner's assumptions
    differ from the world, and the kinds of warning its plans carried (with their first)."""
    out = [f"note: {n}" for n in trace["summary"].get("assumptions", [])]
    for code in trace["summary"].get("warnings", []):
        first = next(w for c in trace["cycles"] for w in c["warnings"] if w["code"] == code)
        count = sum(w["code"] == code for c in trace["cycles"] for w in c["warnings"])
        out.append(f"warning: {code} in {count} plan(s), first: {first['message']}")
    return out


HEADER = (
    f"{'scenario':<19} {'planner':<14} {'collision':<9} {'min_gap':>7} {'min_a':>6} "
    f"{'∫j²':>9} {'intv':>5} {'fallb':>5} {'mean_v':>6} {'plan_ms':>7}"
)
