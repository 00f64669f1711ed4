"""schemathesis hooks (`SCHEMATHESIS_HOOKS=<this file>`): the bodies it generates as valid obey
the rules the OpenAPI document cannot state (`openapi_rules.py`); the ones it generates as
invalid are sent as they are.

A session's plan is held to its session's crossings: the sessions the run creates are kept
here by id with their crossings' ids (from the 201 documents), and just before a plan is sent
to a session (its id is known only then, in stateful runs) its observation names only those."""

from __future__ import annotations

import sys
import threading
from pathlib import Path
from typing import Any

import schemathesis
from schemathesis.core.parameters import ParameterLocation

sys.path.insert(0, str(Path(__file__).parent))
from openapi_rules import follow_rules

SESSION_PLAN = "/v1/sessions/{id}/plan"
_CROSSINGS: dict[str, list[str]] = {}  # session id → its crossings' ids
_LOCK = threading.Lock()


def _positive(case: schemathesis.Case) -> bool:
    return bool(case.meta) and not case.meta.is_negative_at(ParameterLocation.BODY)


@schemathesis.hook
def map_case(context: schemathesis.HookContext, case: schemathesis.Case) -> schemathesis.Case:
    if _positive(case):
        follow_rules(case.operation.path, case.body)
    return case


@schemathesis.hook
def before_call(
    context: schemathesis.HookContext, case: schemathesis.Case, kwargs: dict[str, Any]
) -> None:
    if case.operation.path != SESSION_PLAN or not _positive(case):
        return
    sid = str((case.path_parameters or {}).get("id"))
    with _LOCK:
        known = list(_CROSSINGS.get(sid, ()))
    follow_rules(SESSION_PLAN, case.body, known)


@schemathesis.hook
def after_call(context: schemathesis.HookContext, case: schemathesis.Case, response: Any) -> None:
    if case.operation.path != "/v1/sessions" or response.status_code != 201:
        return
    try:
        doc = response.json()
        ids = [c["id"] for c in doc.get("crossings", [])]
        sid = str(doc["id"])
    except (ValueError, KeyError, TypeError, AttributeError):
        return
    with _LOCK:
        _CROSSINGS[sid] = ids
