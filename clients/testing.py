"""Starting the service for tests and tools: `hopeplan serve` as a subprocess, exactly as the
Docker image runs it, on free loopback ports.

    with start_service() as svc, RestClient(svc.url) as client:
        plan = client.plan({"t": 0.0, "ego": {"p": 0.0, "v": 14.0}, "fov_end": 40.0})
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from clients.client.errors import ServiceError
from clients.client.rest import RestClient
from clients.client.zenoh_client import wait_alive

DOCKERFILE = Path(__file__).resolve().parents[1] / "docker" / "Dockerfile"
# The image's command, for installs without the source tree (a test keeps both equal).
DEFAULT_COMMAND = (
    "hopeplan",
    "serve",
    "--host",
    "0.0.0.0",
    "--port",
    "8000",
    "--zenoh-listen",
    "tcp/0.0.0.0:7447",
)


def dockerfile_command(path: Path = DOCKERFILE) -> list[str]:
    """ENTRYPOINT + CMD of the image (exec or shell form), the last of each stage winning."""
    entry: list[str] = []
    cmd: list[str] = []
    lines = path.read_text().replace("\\\n", " ").splitlines()
    for line in lines:
        words = line.strip().split(None, 1)
        if len(words) != 2 or words[0].upper() not in ("CMD", "ENTRYPOINT", "FROM"):
            continue
        instr, rest = words[0].upper(), words[1].strip()
        if instr == "FROM":
            entry, cmd = [], []
            continue
        args = json.loads(rest) if rest.startswith("[") else shlex.split(rest)
        if instr == "CMD":
            cmd = [str(a) for a in args]
        else:
            entry = [str(a) for a in args]
    if not entry + cmd:
        raise ValueError(f"{path}: no CMD or ENTRYPOINT")
    return entry + cmd


def service_command(
    host: str, port: int, zenoh_listen: str, extra: Sequence[str] = ()
) -> list[str]:
    """The image's command with the address flags overridden, ready to run here."""
    try:
        base = dockerfile_command()
    except FileNotFoundError:
        base = list(DEFAULT_COMMAND)
    overrides = {"--host": host, "--port": str(port), "--zenoh-listen": zenoh_listen}
    out: list[str] = []
    args = iter(base)
    for arg in args:
        name = arg.split("=", 1)[0]
        if name in overrides:
            if "=" not in arg:
                next(args, None)
            out += [name, overrides.pop(name)]
        else:
            out.append(arg)
    for name, value in overrides.items():
        out += [name, value]
    out += list(extra)
    if out[:1] == ["hopeplan"]:
        out = _resolve_hopeplan() + out[1:]
    return out


def _resolve_hopeplan() -> list[str]:
    """`hopeplan` of this environment; before the CLI exists, its `serve` is service.main."""
    if importlib.util.find_spec("clients.cli") is None:
        return [
            sys.executable,
            "-c",
            "import sys; from service.main import main; sys.exit(main(sys.argv[2:]))",
        ]
    script = Path(sys.executable).parent / "hopeplan"
    if script.exists():
        return [str(script)]
    found = shutil.which("hopeplan")
    return (
        [found]
        if found
        else [sys.executable, "-c", "import sys; from clients.cli import main; sys.exit(main())"]
    )


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


@dataclass
class RunningService:
    """A service started by `start_service`."""

    url: str
    zenoh: str
    prefix: str
    process: subprocess.Popen[bytes]
    command: list[str]
    log_path: Path
    exit_code: int | None = field(default=None)

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def stop(self, timeout: float = 5.0) -> int:
        """SIGTERM, then wait `timeout` s; raises RuntimeError (after killing) if it hangs."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5.0)
                raise RuntimeError(
                    f"the service did not exit within {timeout} s of SIGTERM\n{self.log()[-2000:]}"
                ) from None
        self.exit_code = self.process.returncode
        return self.exit_code


@contextlib.contextmanager
def start_service(
    extra_args: Sequence[str] = (),
    *,
    host: str = "127.0.0.1",
    env: Mapping[str, str] | None = None,
    startup_timeout: float = 60.0,
    stop_timeout: float = 5.0,
    prefix: str = "hopeplan",
    zenoh: bool = True,
) -> Iterator[RunningService]:
    """Run `hopeplan serve` (the image's command) on free loopback ports until the block ends.

    Waits for `/healthz` and (with `zenoh`) the Zenoh liveliness token; on exit sends SIGTERM
    and raises RuntimeError if the process does not exit within `stop_timeout` seconds.
    """
    port = free_port(host)
    listen = f"tcp/{host}:{free_port(host)}" if zenoh else "none"
    extra = list(extra_args)
    if prefix != "hopeplan":
        extra += ["--zenoh-prefix", prefix]
    cmd = service_command(host, port, listen, extra)
    fd, log_name = tempfile.mkstemp(prefix="hopeplan-serve-", suffix=".log")
    log_path = Path(log_name)
    root = str(Path(__file__).resolve().parents[1])
    child_env = {**os.environ, **(env or {})}
    child_env["PYTHONPATH"] = os.pathsep.join(
        p for p in (root, child_env.get("PYTHONPATH", "")) if p
    )
    with os.fdopen(fd, "wb") as log_file:
        proc = subprocess.Popen(
            cmd, stdout=log_file, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=child_env
        )
    svc = RunningService(
        f"http://{host}:{port}", listen if zenoh else "", prefix, proc, cmd, log_path
    )
    try:
        wait_ready(proc, svc.url, svc.zenoh, prefix, startup_timeout, svc.log)
        yield svc
    finally:
        try:
            svc.stop(stop_timeout)
        finally:
            with contextlib.suppress(OSError):
                log_path.unlink()


def wait_ready(
    process: subprocess.Popen[Any],
    url: str,
    zenoh: str = "",
    prefix: str = "hopeplan",
    timeout: float = 30.0,
    log: Callable[[], str] = lambda: "",
) -> None:
    """Until `url` answers `/healthz` (and, with a `zenoh` endpoint, its liveliness token is
    seen); RuntimeError, with the end of `log()`, if `process` exits or time runs out."""
    end = time.monotonic() + timeout
    while True:
        if process.poll() is not None:
            raise RuntimeError(f"the service exited with {process.returncode}\n{log()[-3000:]}")
        try:
            with RestClient(url, timeout=1.0) as probe:
                probe.healthz()
            break
        except ServiceError:
            pass
        if time.monotonic() > end:
            raise RuntimeError(f"no /healthz within {timeout} s\n{log()[-3000:]}")
        time.sleep(0.05)
    if zenoh and not wait_alive(zenoh, prefix, max(1.0, end - time.monotonic())):
        raise RuntimeError(f"no Zenoh liveliness token at {zenoh}\n{log()[-3000:]}")
