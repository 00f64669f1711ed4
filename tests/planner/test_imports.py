"""`planner` is pure numerics: importing all of it pulls in no web, wire or messaging stack."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import planner

FORBIDDEN = ("fastapi", "pydantic", "zenoh", "uvicorn", "httpx", "starlette")

PROBE = """
import importlib, json, pkgutil, sys
import planner
names = sorted(m.name for m in pkgutil.walk_packages(planner.__path__, "planner."))
for name in names:
    importlib.import_module(name)
print(json.dumps({"imported": names, "modules": sorted(sys.modules)}))
"""


def test_planner_imports_none_of_the_service_stack() -> None:
    root = Path(planner.__file__).resolve().parent.parent
    out = subprocess.run(
        [sys.executable, "-c", PROBE],
        capture_output=True,
        text=True,
        cwd=root,
        check=True,
        timeout=120,
    )
    report = json.loads(out.stdout.strip().splitlines()[-1])
    # The probe really imported the core modules, not just the package.
    assert {
        "planner.tree",
        "planner.checks",
        "planner.crossing_checks",
        "planner.reach",
        "planner.segments",
        "planner.tracker",
        "planner.visibility",
        "planner.config",
        "planner.planners",
        "planner.reference",
    } <= set(report["imported"])
    leaked = sorted(m for m in report["modules"] if m.split(".")[0] in FORBIDDEN)
    assert leaked == []


def test_the_probe_detects_a_forbidden_import() -> None:
    """The check above can fail: the same probe sees httpx once something imports it."""
    out = subprocess.run(
        [sys.executable, "-c", "import httpx; " + PROBE],
        capture_output=True,
        text=True,
        cwd=Path(planner.__file__).resolve().parent.parent,
        check=True,
        timeout=120,
    )
    modules = json.loads(out.stdout.strip().splitlines()[-1])["modules"]
    assert "httpx" in modules
