"""What each installation brings: the planner alone, the clients without the service, and a
command line that says which extra a missing piece comes with."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SERVICE_STACK = {"fastapi", "uvicorn", "pydantic_settings", "starlette", "httptools", "uvloop"}

# Makes the named top-level modules unimportable in a child interpreter, as if not installed.
BLOCK = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in {blocked!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, Block())
"""


def extras() -> dict[str, list[str]]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return {"": project["dependencies"], **project["optional-dependencies"]}


def names(requirements: list[str]) -> set[str]:
    return {re.split(r"[<>=\[ ]", r, maxsplit=1)[0].lower() for r in requirements}


def run(code: str, blocked: set[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", BLOCK.format(blocked=blocked) + code],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )


def test_the_planner_and_the_client_extra_pull_in_no_service_stack():
    groups = extras()
    wheels = {n.replace("_", "-") for n in SERVICE_STACK}
    assert names(groups[""]) == {"numpy", "scipy", "casadi", "osqp", "daqp", "pydantic"}
    assert names(groups["client"]) & wheels == set()
    assert "hopeplan" not in names(groups["client"])
    assert wheels - {"starlette"} <= names(groups["service"])


def test_the_clients_work_without_the_service_installed():
    done = run(
        "from clients.client import RestClient, ServiceError\n"
        "from clients.client import PlanStream, ZenohClient\n"
        "RestClient('http://127.0.0.1:9')\n"
        "print('ok')\n",
        SERVICE_STACK | {"service", "matplotlib"},
    )
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_simulate_needs_only_the_planner_and_pydantic():
    done = run(
        "from clients.cli import main\n"
        "raise SystemExit(main(['simulate', 'crest-free', '--no-smoothing']))\n",
        SERVICE_STACK | {"matplotlib", "zenoh", "orjson"},
    )
    assert done.returncode == 0, done.stderr
    assert "crest-free" in done.stdout


@pytest.mark.parametrize(
    ("argv", "blocked", "extra"),
    [
        (["serve", "--port", "1"], {"fastapi", "uvicorn"}, "service"),
        (
            ["simulate", "crest-free", "--plot", "/tmp/never.png", "--no-smoothing"],
            {"matplotlib"},
            "plot",
        ),
    ],
)
def test_a_missing_extra_is_named_in_one_line(argv, blocked, extra):
    done = run(f"from clients.cli import main\nraise SystemExit(main({argv!r}))\n", blocked)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"pip install 'hopeplan[{extra}]'" in lines[0]
