"""schemathesis hooks (`SCHEMATHESIS_HOOKS=<this file>`): the bodies it generates as valid obey
the rules the OpenAPI document cannot state (`openapi_rules.py`); the ones it generates as
invalid are sent as they are."""

from __future__ import annotations

import sys
from pathlib import Path

import schemathesis
from schemathesis.core.parameters import ParameterLocation

sys.path.insert(0, str(Path(__file__).parent))
from openapi_rules import follow_rules


@schemathesis.hook
def map_case(context: schemathesis.HookContext, case: schemathesis.Case) -> schemathesis.Case:
    if not case.meta or case.meta.is_negative_at(ParameterLocation.BODY):
        return case
    follow_rules(case.operation.path, case.body)
    return case
