"""`microvib lab`: the router and the four services as supervised child processes.

Start order: router, plant, DAQ, controller, UI (and `microvib lab`'s ADS server,
microvib-ads, unless --no-ads); the lab waits until every service's
liveliness token is present. Supervision: a child that dies is reported and, unless it is
restartable, the lab stops everything and exits non-zero. Ctrl-C or SIGTERM stops every
child (SIGTERM, then SIGKILL after a grace period). Children are started with a parent-death
signal, so even a SIGKILLed lab leaves no orphan behind. With `--plant external` no plant
is started: the lab prints what a driver needs and reports it coming and going
(`external.py`).

Credentials: every process authenticates with the router as its role (`microvib.credentials`):
the router gets the credentials file as its dictionary, each child its role's user and
password in MICROVIB_USER / MICROVIB_PASSWORD, the lab's supervisor session is role `lab`
and `Lab.link` (the operator's session: `microvib run`, tests) role `cli`. In production
mode the bundled development credentials are refused before anything starts. With direct
links (`--tls-dir DIR --direct`) the controller, plant and DAQ also link to each other and
authenticate by certificate only (`direct_env`; README "Direct links").
"""

from __future__ import annotations

import argparse
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import BinaryIO

from microvib.master_ui.shell.net import check_port_free, endpoint_port, free_port
from microvib.proto import credentials as cr
from microvib.proto import realtime as rt
from microvib.proto.arguments import add_rig_file, add_rig_key
from microvib.proto.settings import DEFAULT_ROUTER_PORT, LinkSettings, link_settings
from microvib.proto.transport import Link, router_config_file

SERVICES = ("plant", "daq", "controller", "ui")
ADS_SERVICE = "ads"  # microvib-ads: `microvib lab` starts it after these (--no-ads: not)
ADS_STATUS_PERIOD_S = "0.05"  # with ADS: controller status at 20 Hz (cycle-count notifications)
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child before exec: get SIGTERM when the lab process dies, however it dies."""
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    os.setsid()


@dataclass
class LabOptions:
    """What a lab runs. Ports and the rig key are the only things two labs must not share."""

    port: int = DEFAULT_ROUTER_PORT
    rig_key: str = "paper"
    pace: str = "fast"
    rig_file: str | None = None
    plant_model: str | None = None
    ui_port: int = 8080
    log_dir: Path | None = None
    recordings_dir: str | None = None
    extra_env: dict[str, str] = field(default_factory=dict)
    services: tuple[str, ...] = SERVICES
    start_timeout_s: float = 30.0
    restart: tuple[str, ...] = ()  # services the supervisor restarts when they die
    credentials_file: str | None = None  # default: $MICROVIB_LAB_CREDENTIALS, else dev file
    production: bool = False  # also on with MICROVIB_PRODUCTION=1
    operator_session: bool = True  # open Lab.link (role cli); `microvib lab` has no use for it
    ads_port: int = 48898  # the ADS server's AMS/TCP port (when "ads" is in services)
    tls_dir: str | None = None  # certificates of `python -m microvib.tls make`: mutual TLS
    # direct links: the block processes link to each other (needs tls_dir); the ports their
    # listeners take are chosen at start unless given
    direct: bool = False
    direct_ports: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.direct and not self.tls_dir:
            raise ValueError("direct links need mutual TLS: make certificates with `python -m "
                             "microvib.tls make DIR` and give that DIR (--tls-dir)")

    @property
    def endpoint(self) -> str:
        return f"{'tls' if self.tls_dir else 'tcp'}/127.0.0.1:{self.port}"

    def tls_env(self, role: str) -> dict[str, str]:
        """A role's TLS link settings (environment), with its own client certificate."""
        if not self.tls_dir:
            return {}
        d = Path(self.tls_dir).resolve()
        return {"MICROVIB_TLS_ROOT_CA": str(d / "ca.pem"),
                "MICROVIB_TLS_CERT": str(d / f"{role}.pem"),
                "MICROVIB_TLS_KEY": str(d / f"{role}.key")}


def service_argv(name: str, opts: LabOptions) -> list[str]:
    """The command line of one service (the same entry points docker-compose uses)."""
    py = [sys.executable, "-m"]
    match name:
        case "router":
            argv = [*py, "microvib.router", "--listen", opts.endpoint, "--credentials",
                    str(cr.resolve_file(opts.credentials_file))]
            argv += ["--tls-dir", opts.tls_dir, "--mtls"] if opts.tls_dir else []
            return argv + (["--cert-auth"] if opts.direct else [])
        case "plant":
            argv = [*py, "microvib.plant_sim"]
            if opts.rig_file:
                argv += ["--rig", opts.rig_file]
            if opts.plant_model:
                argv += ["--model", opts.plant_model]
            return argv
        case "daq":
            return [*py, "microvib.daq"]
        case "controller":
            return [*py, "microvib.controller", "--pace", opts.pace]
        case "ui":
            return [*py, "microvib.master_ui", "--port", str(opts.ui_port)]
        case "ads":
            return [*py, "microvib.ads", "--port", str(opts.ads_port)]
    raise ValueError(f"unknown service {name!r}")


# Direct links: who accepts them, and whom each block process links to (those that start
# before it). The UI, CLI and ADS stay clients of the router.
DIRECT_LISTENERS = ("plant", "daq")
DIRECT_UPSTREAM = {"plant": (), "daq": ("plant",), "controller": ("plant", "daq")}


def direct_env(name: str, opts: LabOptions) -> dict[str, str]:
    """A block process's link settings for direct links (none for the others)."""
    if not opts.direct or name not in DIRECT_UPSTREAM:
        return {}
    ends = {n: f"tls/127.0.0.1:{opts.direct_ports[n]}" for n in DIRECT_LISTENERS}
    env = {"MICROVIB_LINK_MODE": "peer", "MICROVIB_PEER_ACL": str(router_config_file()),
           "MICROVIB_CONNECT": ",".join([opts.endpoint,
                                         *(ends[u] for u in DIRECT_UPSTREAM[name])])}
    if name in ends:
        env["MICROVIB_LISTEN"] = ends[name]
    return env


def service_env(name: str, opts: LabOptions, creds: dict[str, str] | None = None
                ) -> dict[str, str]:
    """A child's environment: the lab's endpoint and rig, its role's credentials."""
    inherited = {k: v for k, v in os.environ.items() if k != "MICROVIB_CREDENTIALS_FILE"}
    role: dict[str, str] = {}
    if name in cr.ROLES and not opts.direct:  # direct links: certificates only
        role = cr.role_env(name, creds if creds else cr.load(opts.credentials_file)[1])
    env = {**inherited, "PYTHONUNBUFFERED": "1", "MICROVIB_CONNECT": opts.endpoint,
           "MICROVIB_RIG": opts.rig_key, **role, **opts.tls_env(name), **direct_env(name, opts),
           **opts.extra_env}
    if opts.recordings_dir:
        env["MICROVIB_DAQ_RECORDINGS_DIR"] = opts.recordings_dir
    if opts.pace == "realtime" and name in rt.ROLE_PRIORITY:
        # the block processes schedule themselves real-time (unless MICROVIB_REALTIME=0)
        env.setdefault(rt.ENV_SWITCH, "1")
    if name == "controller" and ADS_SERVICE in opts.services:
        env.setdefault("MICROVIB_CONTROLLER_STATUS_PERIOD_S", ADS_STATUS_PERIOD_S)
    return env


class Lab:
    """The running lab. Use as a context manager; `stop()` is idempotent."""

    def __init__(self, opts: LabOptions) -> None:
        self.opts = opts
        self.children: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: list[BinaryIO] = []
        self._supervisor: Link | None = None
        self._cli: Link | None = None
        self._creds: dict[str, str] = {}
        self._stopping = threading.Event()

    @property
    def link(self) -> Link | None:
        """The operator's session (role cli: commands, subscriptions); None before start,
        after stop, and without `operator_session`."""
        return self._cli

    def _link_settings(self, role: str) -> LinkSettings:
        tls = {k.removeprefix("MICROVIB_").lower(): v
               for k, v in self.opts.tls_env(role).items()}
        if self.opts.direct:  # certificates only
            return LinkSettings(rig=self.opts.rig_key, connect=[self.opts.endpoint], **tls)
        return link_settings(role, self.opts.rig_key, [self.opts.endpoint], self._creds,
                             **tls)

    def check_credentials(self) -> None:
        """Load the credentials file; CredentialsError when it is unusable or, in production
        mode, the bundled development one. A direct lab uses no passwords (certificates
        only), so it needs no credentials file."""
        if self.opts.direct:
            return
        path, self._creds = cr.load(self.opts.credentials_file)
        if cr.production_requested(self.opts.production):
            cr.check_production(path, self._creds)

    def start(self) -> None:
        self.check_credentials()
        check_port_free(self.opts.endpoint)
        if self.opts.direct and not self.opts.direct_ports:
            self.opts = replace(self.opts, direct_ports={n: free_port()
                                                         for n in DIRECT_LISTENERS})
        if ADS_SERVICE in self.opts.services:  # a clear error, not a dying child
            _check_ads_port(self.opts.ads_port)
        if "ui" in self.opts.services and self.opts.ui_port:
            _check_port("UI", self.opts.ui_port, "--ui-port")
        self._spawn("router")
        self._wait_router()
        self._supervisor = Link(self._link_settings("lab"), "lab")
        if self.opts.operator_session:  # before the services, as callers subscribe at once
            self._cli = Link(self._link_settings("cli"), "cli")
        for name in self.opts.services:
            self._spawn(name)
        self.wait_alive(self.opts.services, self.opts.start_timeout_s)

    def _spawn(self, name: str) -> None:
        out: int | BinaryIO = subprocess.DEVNULL
        if self.opts.log_dir:
            self.opts.log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self.opts.log_dir / f"{name}.log", "ab")  # noqa: SIM115
            self._logs.append(out)
        self.children[name] = subprocess.Popen(
            service_argv(name, self.opts),
            env={**service_env(name, self.opts, self._creds), "MICROVIB_EXIT_WITH_PARENT": "1"},
            stdout=out, stderr=subprocess.STDOUT, preexec_fn=_die_with_parent)

    def _wait_router(self) -> None:
        host, port = endpoint_port(self.opts.endpoint)
        deadline = time.monotonic() + self.opts.start_timeout_s
        import socket
        while time.monotonic() < deadline:
            self._check_children()
            with socket.socket() as s:
                if s.connect_ex((host, port)) == 0:
                    return
            time.sleep(0.05)
        raise TimeoutError(f"router on {self.opts.endpoint} did not come up")

    def wait_alive(self, services: tuple[str, ...], timeout_s: float) -> None:
        assert self._supervisor is not None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._check_children()
            if set(services) <= self._supervisor.alive_services(timeout_s=0.5):
                return
            time.sleep(0.1)
        missing = set(services) - self._supervisor.alive_services()
        raise TimeoutError(f"services not alive after {timeout_s} s: {sorted(missing)}")

    def _check_children(self) -> None:
        for name, proc in self.children.items():
            if proc.poll() is not None:
                raise ChildDied(name, proc.returncode, self.log_path(name))

    def log_path(self, name: str) -> Path | None:
        """Where a service's output goes (None: discarded, no --log-dir)."""
        return self.opts.log_dir / f"{name}.log" if self.opts.log_dir else None

    def supervise(self, poll_s: float = 0.2) -> int:
        """Block until stopped (0) or until a child that may not be restarted dies (1)."""
        while not self._stopping.is_set():
            try:
                self._check_children()
            except ChildDied as exc:
                print(f"microvib lab: {exc}", file=sys.stderr, flush=True)
                if exc.name not in self.opts.restart:
                    return 1
                print(f"microvib lab: restarting {exc.name}", file=sys.stderr, flush=True)
                self._spawn(exc.name)
            self._stopping.wait(poll_s)
        return 0

    def stop(self, grace_s: float = 5.0) -> None:
        self._stopping.set()
        for link in (self._cli, self._supervisor):
            if link is not None:
                link.close()
        self._cli = self._supervisor = None
        order = [n for n in ("ads", "ui", "controller", "daq", "plant", "router")
                 if n in self.children]
        for name in order:
            _terminate(self.children[name], grace_s)
        for f in self._logs:
            f.close()
        self._logs.clear()

    def pids(self) -> dict[str, int]:
        return {name: proc.pid for name, proc in self.children.items()}

    def __enter__(self) -> Lab:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _check_ads_port(port: int) -> None:
    import socket

    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise OSError(f"ADS port {port} on 127.0.0.1 is busy ({exc.strerror}); choose "
                          "another with --ads-port, or --no-ads") from None


class ChildDied(RuntimeError):
    """A service process ended: its name, exit code, and the cause from its log (the
    last line it wrote, e.g. "cannot listen on 127.0.0.1:8080: address in use")."""

    def __init__(self, name: str, code: int | None, log: Path | None = None) -> None:
        cause = _last_line(log) if log is not None else ""
        where = f"; log {log}" if log is not None else "; no log kept (use --log-dir)"
        super().__init__(f"{name} exited with code {code}"
                         + (f": {cause}" if cause else "") + where)
        self.name = name
        self.code = code
        self.log = log


def _last_line(path: Path) -> str:
    """The last non-empty line of a log (the cause a service printed before it ended)."""
    try:
        with path.open("rb") as f:
            f.seek(max(0, f.seek(0, 2) - 4096))
            lines = [ln.strip() for ln in f.read().decode("utf-8", "replace").splitlines()]
    except OSError:
        return ""
    return next((ln for ln in reversed(lines) if ln), "")[:300]


def _check_port(what: str, port: int, flag: str) -> None:
    """Refuse a busy TCP port on loopback before anything starts, naming it and the flag."""
    import socket

    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the servers do
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise OSError(f"{what} port {port} on 127.0.0.1 is busy ({exc.strerror}): "
                          f"another lab or program holds it; choose another with {flag}"
                          ) from None


def _terminate(proc: subprocess.Popen[bytes], grace_s: float) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=grace_s)


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="microvib lab", description=__doc__.split("\n\n")[0])
    p.add_argument("--pace", choices=["fast", "realtime"], default="realtime")
    add_rig_file(p)
    p.add_argument("--port", type=int, default=DEFAULT_ROUTER_PORT, help="router TCP port")
    p.add_argument("--ui-port", type=int, default=8080)
    add_rig_key(p, default="paper")
    p.add_argument("--plant", choices=["sim", "external"], default="sim",
                   help="external: start no plant; print what a driver needs and wait for "
                        "one (microvib.master_ui.shell.external)")
    p.add_argument("--log-dir", type=Path, default=Path("runs/logs"))
    p.add_argument("--restart", default="", metavar="SVC,...",
                   help="services to restart when they die (default: none; any death ends "
                        "the lab with exit code 1)")
    p.add_argument("--credentials", metavar="FILE",
                   help="credentials file, one 'role:password' line per role (default: "
                        f"${cr.FILE_ENV}, else the development file {cr.DEV_FILE.name})")
    p.add_argument("--production", action="store_true",
                   help=f"refuse the development credentials (also {cr.PRODUCTION_ENV}=1)")
    p.add_argument("--ads-port", type=int, default=48898,
                   help="AMS/TCP port of the ADS server (microvib-ads, on 127.0.0.1)")
    p.add_argument("--no-ads", action="store_true", help="do not start the ADS server")
    p.add_argument("--tls-dir", metavar="DIR",
                   help="links over mutual TLS with the certificates of `python -m "
                        "microvib.tls make DIR`")
    p.add_argument("--direct", action="store_true",
                   help="with --tls-dir: the controller, plant and DAQ link to each other "
                        "directly, each guarding its links with the router's access rules "
                        "(the block path skips the router's hop)")
    return p.parse_args(argv)


def realtime_precheck(prog: str, seconds: float = 0.5) -> bool:
    """Before a realtime lab: a short probe of this host (`microvib doctor`'s). Warns on
    stderr with the reasons when realtime is not expected to hold; True when it is."""
    report = rt.examine(seconds)
    if not report["realtime_ready"]:
        print(f"{prog}: warning: realtime is not expected to hold on this host: "
              + "; ".join(report["reasons"]) + " (`microvib doctor` for the figures and "
              "what to change)", file=sys.stderr)
    return bool(report["realtime_ready"])


def command(name: str, argv: list[str]) -> int:
    args = parse_args(argv)
    if args.pace == "realtime":
        realtime_precheck("microvib lab")
    try:
        opts = LabOptions(port=args.port, rig_key=args.rig_key, pace=args.pace,
                          rig_file=args.rig_file, ui_port=args.ui_port, log_dir=args.log_dir,
                          restart=tuple(s for s in args.restart.split(",") if s),
                          credentials_file=args.credentials, production=args.production,
                          operator_session=False, ads_port=args.ads_port,
                          tls_dir=args.tls_dir, direct=args.direct,
                          services=SERVICES if args.no_ads else (*SERVICES, ADS_SERVICE))
    except ValueError as exc:
        print(f"microvib lab: {exc}", file=sys.stderr)
        return 2
    if args.plant == "external":
        from microvib.master_ui.shell.external import external_options
        opts = external_options(opts)
    lab = Lab(opts)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: lab._stopping.set())
    try:
        lab.start()
    except (OSError, TimeoutError, ChildDied, cr.CredentialsError) as exc:
        print(f"microvib lab: {exc}", file=sys.stderr)
        lab.stop()
        return 2
    print(f"microvib lab: all services alive (pace {opts.pace}, router {opts.endpoint})")
    print("microvib lab: pids " + " ".join(f"{n}={pid}" for n, pid in lab.pids().items()))
    if ADS_SERVICE in opts.services:
        print(f"microvib lab: ADS at 127.0.0.1:{opts.ads_port} (AMS Net ID 127.0.0.1.1.1, "
              "port 851)")
    print(f"microvib lab: UI at http://127.0.0.1:{opts.ui_port}/  (Ctrl-C stops the lab)",
          flush=True)
    if args.plant == "external":
        from microvib.master_ui.shell.external import start_watch
        start_watch(lab)
    code = lab.supervise()
    lab.stop()
    print("microvib lab: stopped", flush=True)
    return code
