"""The request rules the OpenAPI document cannot state, because they tie fields together, as the
service documents them (`docs/CONTRACTS.md`, the schemas' descriptions).

`follow_rules(path, body)` changes a schema-valid request body as little as it can so that it
also obeys them. The schemathesis run (`test_service_openapi.py`, hooks in
`schemathesis_hooks.py`) applies it to the bodies it generates as valid, and only to those;
`test_service_openapi.py` also holds that the service refuses each broken rule with a 422
naming the field, so the repair hides nothing but these rules.

The rules:
- config: v_des ≤ ego_limits.v_max; t_p < horizon; dt_out ≤ t_p and divides it; qp_dt ≤ t_p
  and divides it; horizon / dt_out ≤ MAX_TRAJECTORY_SAMPLES; horizon / qp_dt ≤ 500;
  levels × bins × samples ≤ MAX_TREE_WORK.
- visibility: crest r_crest ≤ r_max; table p_ego strictly increasing, fov_end ≥ p_ego.
- observation: fov_end ≥ ego.p; vehicle ids unique; without a visibility model (`observed`)
  fov_end is required (a session's plan does not know its session's model here, so it always
  brings one).
- hidden_lower ≥ observation.ego.p.
- crossings (of a plan request or a session): ids unique; zone `[z_in, z_out]` with
  z_out > z_in; visibility table p_ego strictly increasing.
- observation crossings: ids unique, each a crossing of the request (`/v1/plan`) or of the
  session (`/v1/sessions/{id}/plan`: `session_crossings`, the ids the session was created
  with; the hooks keep them from the sessions' documents); vehicle ids unique per crossing.

Beyond these, a session's plans always bring a fov_end, so that a session with a model is
not fuzzed with observations that leave it out (the REST tests cover that case).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from planner import PlannerConfig
from planner.config import MAX_HORIZON
from planner.visibility import P_MODEL
from service.schemas import MAX_TRAJECTORY_SAMPLES, MAX_TREE_WORK, POSITION

MAX_QP_KNOTS = 500
_D = PlannerConfig().to_dict()


def follow_rules(path: str, body: Any, session_crossings: Sequence[str] | None = None) -> Any:
    """`body` (a schema-valid request for `path`, changed in place) obeying the rules above;
    for a session's plan, `session_crossings` are the ids of the session's crossings (None:
    not known here, the observation's crossing ids are only made unique)."""
    if not isinstance(body, dict):
        return body
    if path in ("/v1/plan", "/v1/sessions"):
        if isinstance(body.get("config"), dict):
            _config(body["config"])
        if isinstance(body.get("visibility"), dict):
            _visibility(body["visibility"])
        if isinstance(body.get("crossings"), list):
            _crossings(body["crossings"])
    if path == "/v1/plan" and isinstance(body.get("observation"), dict):
        vis = body.get("visibility")
        known = [c["id"] for c in body.get("crossings", [])]
        _observation(
            body["observation"], not isinstance(vis, dict) or vis["kind"] == "observed", known
        )
        p = body["observation"]["ego"]["p"]
        if body.get("hidden_lower") is not None and body["hidden_lower"] < p:
            body["hidden_lower"] = p
    if path == "/v1/sessions/{id}/plan":
        _observation(body, True, session_crossings)
    return body


def _config(cfg: dict[str, Any]) -> None:
    def get(name: str) -> Any:
        return cfg.get(name, _D[name])

    v_max = (cfg.get("ego_limits") or {}).get("v_max", _D["ego_limits"]["v_max"])
    if get("v_des") > v_max:
        cfg["v_des"] = v_max
    t_p, horizon = get("t_p"), get("horizon")
    if horizon <= t_p:  # the rule t_p < horizon, made to hold by as little as it takes
        horizon = cfg["horizon"] = min(2.0 * t_p, MAX_HORIZON)
    if horizon > MAX_QP_KNOTS * t_p:  # no qp_dt dividing t_p keeps 500 knots: the longest that does
        horizon = cfg["horizon"] = MAX_QP_KNOTS * t_p
    # The finest steps that divide t_p, are no finer than asked and keep the sample counts.
    for name, finest, limit in (
        ("dt_out", 0.001, MAX_TRAJECTORY_SAMPLES),
        ("qp_dt", 0.01, MAX_QP_KNOTS),
    ):
        step = get(name)
        if step > t_p or not _divides(step, t_p) or horizon / step > limit:
            most = min(math.floor(t_p / finest), math.floor(t_p * limit / horizon))
            cfg[name] = t_p / max(1, min(math.ceil(t_p / step - 1e-9), most))
    while get("levels") * get("bins") * get("samples") > MAX_TREE_WORK:
        name = max(("samples", "bins", "levels"), key=get)
        cfg[name] = max(get(name) // 2, 2 if name == "samples" else 1)


def _divides(step: float, total: float) -> bool:
    n = round(total / step)
    return n >= 1 and abs(n * step - total) < 1e-9


def _visibility(vis: dict[str, Any]) -> None:
    if vis.get("kind") == "crest":
        r_max = vis.get("r_max", 50.0)
        if vis.get("r_crest", 15.0) > r_max:
            vis["r_crest"] = r_max
    if vis.get("kind") == "table":
        points: dict[float, float] = {}
        for p, f in vis["points"]:
            points[p] = max(f, p, points.get(p, f))
        vis["points"] = [[p, points[p]] for p in sorted(points)]


def _unique_ids(items: list[dict[str, Any]]) -> None:
    """Ids that repeat get a suffix of their own."""
    seen: set[str] = set()
    for i, item in enumerate(items):
        base, n = item["id"][:100], 0  # ids are at most 128 characters
        while item["id"] in seen:
            item["id"], n = f"{base}~{i}.{n}", n + 1
        seen.add(item["id"])


def _crossings(crossings: list[dict[str, Any]]) -> None:
    _unique_ids(crossings)
    for c in crossings:
        z_in, z_out = sorted(c["zone"])
        if z_in == z_out:  # the least zone the positions' range has room for
            z_in, z_out = (z_in, z_in + 1.0) if z_in + 1.0 <= P_MODEL else (z_out - 1.0, z_out)
        c["zone"] = [z_in, z_out]
        points = {p: seen for p, seen in c["visibility"]["points"]}  # a repeated p_ego: the last
        c["visibility"]["points"] = [[p, points[p]] for p in sorted(points)]


def _observation(
    obs: dict[str, Any], needs_fov_end: bool, crossing_ids: Sequence[str] | None
) -> None:
    p = obs["ego"]["p"]
    if obs.get("fov_end") is not None and obs["fov_end"] < p:
        obs["fov_end"] = p
    if obs.get("fov_end") is None and needs_fov_end:
        obs["fov_end"] = min(p + 50.0, POSITION)
    _unique_ids(obs.get("vehicles", []))
    if "crossings" not in obs:
        return
    seen = obs["crossings"]
    if crossing_ids is None:
        _unique_ids(seen)
    else:  # each one a crossing it knows, once: an id it does not know becomes one unused
        known = [c["id"] for c in seen if c["id"] in crossing_ids]
        free = [cid for cid in crossing_ids if cid not in known]
        kept, used = [], set()
        for c in seen:
            if c["id"] not in crossing_ids or c["id"] in used:
                if not free:
                    continue
                c["id"] = free.pop(0)
            used.add(c["id"])
            kept.append(c)
        obs["crossings"] = kept
    for c in obs["crossings"]:
        _unique_ids(c.get("vehicles", []))
