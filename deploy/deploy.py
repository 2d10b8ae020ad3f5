"""`make deploy`, `make deploy-keys`, `make undeploy`: the laptop's side of putting the daemon on a Pi.

    python deploy/deploy.py install --pi USER@HOST [--port 22] [--config rig.toml] [--prefix /opt/g2p]
                                    [--force-config] [--wheelhouse DIR] [--keys DIR] [--json]
    python deploy/deploy.py keys    --pi USER@HOST [--port 22] [--keys DIR] [--json]
    python deploy/deploy.py remove  --pi USER@HOST [--port 22] [--purge] [--json]
    python deploy/deploy.py wheelhouse DIR [--platform manylinux_2_28_aarch64]

Plain OpenSSH and rsync: this script checks everything it can on the laptop first (the
config, the ssh login, sudo), builds the wheel, copies a staging directory to the Pi and
runs deploy/pi-install.sh there as root; that script does the work and says what it
changed. Then this script waits for the daemon's `hello` over CURVE. Errors are one line
on stderr and exit status 1 (`--debug` shows tracebacks); nothing is written before the
laptop-side checks (PI, the config, ssh, sudo) pass, and nothing is installed on the Pi before
its own checks (Python, SPI, I2C) pass.

A stand-in Pi (the CI test) overrides where things go on the Pi with the environment
variables ETC, STATE, UNIT_DIR, SERVICE_USER, DEV_ROOT, PI_PYTHON, SYSTEMCTL and JOURNALCTL,
forwarded as they are, and STAGE_DIR (the staging directory on the Pi).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
FORWARDED_ENV = ("ETC", "STATE", "UNIT_DIR", "SERVICE_USER", "DEV_ROOT", "PI_PYTHON", "SYSTEMCTL",
                 "JOURNALCTL")
#: where the staging directory goes on the Pi (relative to the login's home unless absolute)
STAGE_DIR = os.environ.get("STAGE_DIR", "~/.cache/g2p-deploy")


class DeployError(Exception):
    """A problem the user can fix; the message is the one line printed."""


@dataclass
class Target:
    """The Pi as ssh sees it."""

    login: str  #: user@host or host
    port: int = 22
    ssh_options: list[str] = field(default_factory=list)

    @property
    def host(self) -> str:
        return self.login.rpartition("@")[2]

    def ssh_command(self) -> list[str]:
        # ssh keeps the first value of an option: SSH_OPTS may override the defaults
        return ["ssh", "-p", str(self.port), *self.ssh_options, "-o", "BatchMode=yes",
                "-o", "ConnectTimeout=10"]

    def run(self, command: str, *, check: bool = True) -> subprocess.CompletedProcess[str]:
        """Run `command` (a shell line) on the Pi; an ssh failure becomes a DeployError."""
        done = subprocess.run([*self.ssh_command(), self.login, command], capture_output=True,
                              text=True, stdin=subprocess.DEVNULL)
        if done.returncode == 255:
            raise DeployError(explain_ssh_failure(self, done.stderr))
        if check and done.returncode != 0:
            raise DeployError(_last_line(done.stderr) or f"`{command}` failed on {self.login}")
        return done

    def copy(self, local_dir: Path, remote_dir: str) -> None:
        ssh = shlex.join(self.ssh_command())
        done = subprocess.run(["rsync", "-a", "--delete", "-e", ssh, f"{local_dir}/",
                               f"{self.login}:{remote_dir}/"], capture_output=True, text=True)
        if done.returncode != 0:
            raise DeployError(f"rsync to {self.login} failed: {_last_line(done.stderr)}")


def explain_ssh_failure(target: Target, stderr: str) -> str:
    """One line saying why ssh could not log in, and what to do."""
    where = f"{target.login} (port {target.port})"
    text = stderr.lower()
    if "could not resolve hostname" in text or "name or service not known" in text:
        return f"cannot resolve {target.host}: check PI=user@host (e.g. PI=pi@raspberrypi.local)"
    if "connection refused" in text:
        return (f"ssh refused on {where}: no SSH server listening there "
                "(enable it with `sudo raspi-config` → Interface Options → SSH, or check PI_PORT)")
    if any(s in text for s in ("timed out", "no route to host", "network is unreachable")):
        return f"host unreachable: {where} does not answer (is the Pi on and on this network?)"
    if "host key verification failed" in text or "remote host identification has changed" in text:
        return (f"the host key of {target.host} is unknown or has changed: "
                f"run `ssh -p {target.port} {target.login}` once and check the fingerprint")
    if "permission denied" in text:
        return (f"ssh refused the login to {where}: install your key with "
                f"`ssh-copy-id -p {target.port} {target.login}`")
    return f"ssh to {where} failed: {_last_line(stderr) or 'no message'}"


def _last_line(text: str) -> str:
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else ""


# -- checks on the laptop -------------------------------------------------------------------

def parse_target(pi: str | None, port: int) -> Target:
    if not pi:
        raise DeployError("no Pi given: make deploy PI=user@host (e.g. PI=pi@raspberrypi.local)")
    if any(c.isspace() for c in pi) or pi.startswith("-") or pi.endswith("@"):
        raise DeployError(f"PI={pi!r} is not user@host (e.g. PI=pi@raspberrypi.local)")
    if not 1 <= port <= 65535:
        raise DeployError(f"PI_PORT={port} is not a TCP port (1..65535)")
    return Target(pi, port, shlex.split(os.environ.get("SSH_OPTS", "")))


def check_config(path: Path, target: Target) -> int:
    """Validate the config as the daemon will; return the daemon's command port."""
    from pi_controller.config import load_config
    from pi_controller.errors import RigError
    from protocol.transport import is_loopback

    if not path.is_file():
        raise DeployError(f"CONFIG={path} does not exist (start from deploy/rig.example.toml)")
    try:
        config = load_config(path, {})
        if config.rig_name == "hardware":
            from pi_controller.hardware_config import parse_config

            parse_config(config.rig)
    except (RigError, ValueError) as exc:
        raise DeployError(f"CONFIG={path}: {exc}") from None
    if is_loopback(config.bind) and target.host not in ("127.0.0.1", "localhost", "::1"):
        raise DeployError(f"CONFIG={path}: daemon.bind is {config.bind}, which the laptop cannot reach: "
                          'set bind = "tcp://0.0.0.0:5555" in [daemon]')
    port = config.bind.rpartition(":")[2]
    if not port.isdigit() or port == "0":
        raise DeployError(f"CONFIG={path}: daemon.bind {config.bind} needs a fixed port for the host")
    return int(port)


def check_login(target: Target) -> None:
    """ssh works and sudo works without a password."""
    target.run("true")
    done = target.run("sudo -n true", check=False)
    if done.returncode != 0:
        user = target.login.partition("@")[0] if "@" in target.login else "this user"
        raise DeployError(f"no sudo on {target.login}: {user} needs passwordless sudo on the Pi "
                          f"({_last_line(done.stderr) or 'sudo failed'})")


def host_keys(keys_dir: Path) -> Path:
    """This laptop's public key, created on first use."""
    from protocol.keys import HOST_KEY, init_keys

    public = keys_dir / f"{HOST_KEY}.key"
    if not (keys_dir / f"{HOST_KEY}.key_secret").is_file():
        init_keys(keys_dir, HOST_KEY)
        print(f"created this laptop's keypair in {keys_dir}")
    return public


# -- building -------------------------------------------------------------------------------

def build_wheel(out: Path) -> Path:
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                           "--disable-pip-version-check", "-w", str(out), str(ROOT)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise DeployError(f"building the wheel failed: {_last_line(done.stderr)}")
    return next(out.glob("g2p_rig-*.whl"))


def build_id(wheel: Path, extra: list[Path]) -> str:
    """A digest of what gets installed: the wheel's contents (not its zip timestamps), the pins."""
    digest = hashlib.sha256()
    with zipfile.ZipFile(wheel) as zf:
        for name in sorted(zf.namelist()):
            digest.update(name.encode())
            digest.update(zf.read(name))
    for path in extra:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def stage(work: Path, config: Path | None, host_key: Path | None, wheelhouse: Path | None) -> str:
    """Fill `work` with what the Pi needs; return the build id ('' without a wheel)."""
    shutil.copy(DEPLOY / "pi-install.sh", work)
    shutil.copy(DEPLOY / "g2p-pi.service.in", work)
    if host_key is not None:
        shutil.copy(host_key, work / "host.key")
    if config is None:
        return ""
    shutil.copy(config, work / "rig.toml")
    shutil.copy(ROOT / "constraints.txt", work)
    wheel = build_wheel(work)
    extra = [work / "constraints.txt"]
    if wheelhouse is not None:
        shutil.copytree(wheelhouse, work / "wheelhouse")
        extra += sorted((work / "wheelhouse").iterdir())
    return build_id(wheel, extra)


def upload(target: Target, work: Path) -> None:
    target.run(f"mkdir -p {STAGE_DIR}")
    target.copy(work, STAGE_DIR)


def remote_script(target: Target, action: str, settings: dict[str, str]) -> subprocess.CompletedProcess[str]:
    env = {name: os.environ[name] for name in FORWARDED_ENV if os.environ.get(name)}
    env.update(settings)
    env["LAPTOP"] = "".join(c if c.isalnum() or c in "-_." else "-" for c in socket.gethostname())
    assignments = " ".join(f"{k}={shlex.quote(v)}" for k, v in sorted(env.items()))
    return target.run(f"sudo -n env {assignments} sh {STAGE_DIR}/pi-install.sh {action}",
                      check=False)


def sections(stdout: str) -> dict[str, str]:
    """The ---name--- … ---end--- blocks the Pi script prints."""
    found: dict[str, str] = {}
    name: str | None = None
    lines: list[str] = []
    for line in stdout.splitlines():
        if name is None and line.startswith("---") and line.endswith("---") and line != "---end---":
            name, lines = line.strip("-"), []
        elif name is not None and line == "---end---":
            found[name] = "\n".join(lines) + "\n"
            name = None
        elif name is not None:
            lines.append(line)
    return found


def save_daemon_key(keys_dir: Path, target: Target, text: str) -> Path:
    """Store the daemon's public key as KEYS/daemon.key (or daemon-HOST.key if another is there)."""
    path = keys_dir / "daemon.key"
    if path.exists() and path.read_text() != text:
        path = keys_dir / f"daemon-{target.host}.key"
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


def wait_for_hello(endpoint: str, keys_dir: Path, daemon_key: Path, timeout_s: float) -> dict[str, Any]:
    from host_learner.client import RigClient, RigUnavailable
    from protocol.transport import ClientKeys

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with RigClient(endpoint, ClientKeys.load(keys_dir, daemon_key), timeout_s=3.0,
                           retries=0) as client:
                return client.hello()
        except RigUnavailable as exc:
            if time.monotonic() > deadline:
                raise DeployError(f"the daemon does not answer hello at {endpoint}: {exc}") from None
            time.sleep(0.5)


# -- the commands ---------------------------------------------------------------------------

def report(args: argparse.Namespace, result: dict[str, Any], lines: list[str]) -> None:
    if args.json:
        print(json.dumps(result, default=str))
    else:
        print("\n".join(lines))


def run_pi(target: Target, action: str, settings: dict[str, str]) -> tuple[list[str], dict[str, str]]:
    """Run the Pi script; its error line (and journal lines) become the DeployError."""
    done = remote_script(target, action, settings)
    if done.returncode != 0:
        raise DeployError(done.stderr.strip() or f"the install script failed on {target.login}")
    steps = [line for line in done.stdout.splitlines()
             if line.split(":", 1)[0] in ("changed", "unchanged", "removed", "kept", "checked", "note")]
    return steps, sections(done.stdout)


def cmd_install(args: argparse.Namespace) -> int:
    target = parse_target(args.pi, args.port)
    port = check_config(args.config, target)
    if args.wheelhouse is not None and not any(args.wheelhouse.glob("*.whl")):
        raise DeployError(f"WHEELHOUSE={args.wheelhouse} holds no wheels (make wheelhouse WHEELHOUSE=DIR)")
    check_login(target)
    public = host_keys(args.keys)
    with tempfile.TemporaryDirectory(prefix="g2p-deploy-") as tmp:
        work = Path(tmp)
        bid = stage(work, args.config, public, args.wheelhouse)
        upload(target, work)
    settings = {"PREFIX": args.prefix, "BUILD_ID": bid, "FORCE_CONFIG": "1" if args.force_config else "0"}
    steps, blocks = run_pi(target, "install", settings)
    daemon_key = save_daemon_key(args.keys, target, blocks["daemon.key"])
    endpoint = f"tcp://{target.host}:{port}"
    hello = wait_for_hello(endpoint, args.keys, daemon_key, args.timeout)
    changed = [s for s in steps if s.startswith("changed")]
    selftest = blocks.get("selftest", "(no self-test result)\n")
    if hello["rig"] != "hardware":
        selftest = f"(nothing to test: the {hello['rig']} rig has no devices)\n"
    lines = [*steps, f"daemon {endpoint}: software {hello['software_version']}, rig {hello['rig']}, "
             f"protocol {hello['protocol_version']}; its public key is {daemon_key}",
             "selftest:", selftest.rstrip(),
             f"deploy: {len(changed)} change(s)" if changed else "deploy: nothing changed"]
    report(args, {"pi": target.login, "endpoint": endpoint, "steps": steps, "changed": len(changed),
                  "daemon_key": str(daemon_key), "hello": hello, "selftest": selftest}, lines)
    return 0


def cmd_keys(args: argparse.Namespace) -> int:
    target = parse_target(args.pi, args.port)
    check_login(target)
    public = host_keys(args.keys)
    with tempfile.TemporaryDirectory(prefix="g2p-deploy-") as tmp:
        stage(Path(tmp), None, public, None)
        upload(target, Path(tmp))
    steps, blocks = run_pi(target, "keys", {"PREFIX": args.prefix})
    daemon_key = save_daemon_key(args.keys, target, blocks["daemon.key"])
    report(args, {"pi": target.login, "steps": steps, "daemon_key": str(daemon_key)},
           [*steps, f"this laptop may now talk to {target.host}; the daemon's public key is {daemon_key}"])
    return 0


def cmd_restart(args: argparse.Namespace) -> int:
    """Restart the service, so that it loads the config `g2p calibrate` or `g2p bringup`
    wrote; the script reports the unit's last journal lines if it does not come back."""
    target = parse_target(args.pi, args.port)
    check_login(target)
    with tempfile.TemporaryDirectory(prefix="g2p-deploy-") as tmp:
        stage(Path(tmp), None, None, None)
        upload(target, Path(tmp))
    steps, _ = run_pi(target, "restart", {"PREFIX": args.prefix})
    report(args, {"pi": target.login, "steps": steps}, steps)
    return 0


def cmd_remove(args: argparse.Namespace) -> int:
    target = parse_target(args.pi, args.port)
    check_login(target)
    with tempfile.TemporaryDirectory(prefix="g2p-deploy-") as tmp:
        stage(Path(tmp), None, None, None)
        upload(target, Path(tmp))
    steps, _ = run_pi(target, "remove", {"PREFIX": args.prefix, "PURGE": "1" if args.purge else "0"})
    report(args, {"pi": target.login, "steps": steps}, steps)
    return 0


def cmd_wheelhouse(args: argparse.Namespace) -> int:
    """Download the Pi's dependencies (the pinned `.[pi]` set) as wheels for a Pi without internet.

    Packages published only as source (sdnotify) are built into pure-Python wheels here
    first; everything else is downloaded for the Pi's platform.
    """
    if str(args.dir) in ("", "."):
        raise DeployError("no directory given: make wheelhouse WHEELHOUSE=DIR (a new directory)")
    if args.dir.exists() and any(args.dir.iterdir()):
        raise DeployError(f"WHEELHOUSE={args.dir} is not empty: give a new directory")
    args.dir.mkdir(parents=True, exist_ok=True)
    constraints = ["-c", str(ROOT / "constraints.txt")]
    try:
        with tempfile.TemporaryDirectory(prefix="g2p-wheel-") as tmp:
            wheel = build_wheel(Path(tmp))
            native = Path(tmp) / "native"
            pip(["download", "-d", str(native), *constraints, f"{wheel}[pi]"])
            sources = [str(p) for p in native.iterdir() if not p.name.endswith(".whl")]
            if sources:
                pip(["wheel", "--no-deps", "-w", str(args.dir), *sources])
            platform = ["--platform", args.platform, "--only-binary=:all:",
                        "--python-version", args.python_version] if args.platform else []
            pip(["download", "-d", str(args.dir), "--find-links", str(args.dir), *platform,
                 *constraints, f"{wheel}[pi]"])
    except DeployError:
        shutil.rmtree(args.dir, ignore_errors=True)
        raise
    for own in args.dir.glob("g2p_rig-*.whl"):  # the daemon itself travels separately
        own.unlink()
    count = len(list(args.dir.glob("*.whl")))
    print(f"{count} wheels in {args.dir} (deploy with WHEELHOUSE={args.dir})")
    return 0


def pip(arguments: list[str]) -> None:
    done = subprocess.run([sys.executable, "-m", "pip", "--quiet", "--disable-pip-version-check",
                           *arguments], capture_output=True, text=True)
    if done.returncode != 0:
        raise DeployError(f"pip {arguments[0]} failed: {_last_line(done.stderr)}")


def build_parser() -> argparse.ArgumentParser:
    from host_learner.user_config import default_keys

    parser = argparse.ArgumentParser(prog="deploy", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--pi", default=os.environ.get("PI"), help="user@host of the Pi (make: PI=)")
        p.add_argument("--port", type=int, default=22, help="its ssh port (make: PI_PORT=)")
        p.add_argument("--prefix", default="/opt/g2p", help="install prefix on the Pi (make: PREFIX=)")
        p.add_argument("--keys", type=Path, default=default_keys(),
                       help="this laptop's key directory (default ~/.config/g2p/keys; env G2P_KEYS)")
        p.add_argument("--json", action="store_true", help="print one JSON object")

    install = sub.add_parser("install", help="install or update the daemon")
    common(install)
    install.add_argument("--config", type=Path, default=DEPLOY / "rig.example.toml",
                         help="the rig's TOML config (make: CONFIG=)")
    install.add_argument("--force-config", action="store_true",
                         help="replace the Pi's config (kept otherwise; make: FORCE_CONFIG=1)")
    install.add_argument("--wheelhouse", type=Path, help="install offline from these wheels")
    install.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for hello")
    install.set_defaults(func=cmd_install)
    keys = sub.add_parser("keys", help="authorise this laptop on a deployed Pi")
    common(keys)
    keys.set_defaults(func=cmd_keys)
    restart = sub.add_parser("restart", help="restart the service (it loads its config at start)")
    common(restart)
    restart.set_defaults(func=cmd_restart)
    remove = sub.add_parser("remove", help="stop and remove the service")
    common(remove)
    remove.add_argument("--purge", action="store_true", help="also remove journal, keys and config")
    remove.set_defaults(func=cmd_remove)
    wheels = sub.add_parser("wheelhouse", help="download the Pi's wheels for an offline install")
    wheels.add_argument("dir", type=Path)
    wheels.add_argument("--platform", default="manylinux_2_28_aarch64",
                        help="the Pi's wheel platform ('' for this machine's)")
    wheels.add_argument("--python-version", default="3.11", help="the Pi's Python (Bookworm: 3.11)")
    wheels.set_defaults(func=cmd_wheelhouse)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except DeployError as exc:
        if args.debug:
            raise
        print(f"deploy: error: {exc}" if not str(exc).startswith("deploy: error:") else str(exc),
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
