"""Options every command that talks to a daemon shares, and the connection they make.

The daemon is named by `--pi tcp://HOST:PORT`, or `--pi @FILE`, the ready file a daemon
writes once it serves (`g2p-pi serve --ready-file FILE`): its endpoint, and its public key,
or null for a daemon without CURVE, which then connects without keys. Without `--pi`,
`G2P_PI` or the `pi` of ~/.config/g2p/config.toml names it (host_learner/user_config.py).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from host_learner.client import RigClient, RigUnavailable, load_client_keys
from host_learner.errors import ConfigError
from host_learner.user_config import default_keys, default_pi
from protocol.cli_args import positive_float
from protocol.endpoints import parse_endpoint
from protocol.transport import ClientKeys


def add_rig_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--pi", metavar="tcp://HOST:PORT|@FILE",
                        help="the daemon's command endpoint, or @FILE, a daemon's ready file "
                             "(default: env G2P_PI, else `pi` in ~/.config/g2p/config.toml)")
    add_key_args(parser)
    parser.add_argument("--timeout-s", "--timeout", dest="timeout", type=positive_float,
                        default=10.0, help="seconds to wait for each reply (default %(default)s)")


def add_key_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--keys", type=Path,
                        help="host key directory (default ~/.config/g2p/keys; env G2P_KEYS, or "
                             "`keys` in ~/.config/g2p/config.toml)")
    parser.add_argument("--pi-key", type=Path,
                        help="the daemon's public key file (default KEYS/daemon.key; with --pi "
                             "@FILE, the key the file holds)")
    parser.add_argument("--insecure", action="store_true",
                        help="connect without CURVE (only to a daemon started with no keys)")


@dataclass(frozen=True)
class Connection:
    """Where the daemon is and how to reach it."""

    endpoint: str
    keys: ClientKeys | None  #: None: without CURVE


def resolve(args: Any) -> Connection:
    """The daemon `args` name (`--pi`, else G2P_PI, else the config file), checked, and the
    keys to reach it with; a ConfigError or RigUnavailable names what is missing."""
    pi = args.pi or default_pi()
    if pi is None:
        raise ConfigError("no daemon named: give --pi tcp://HOST:PORT (or --pi @READY_FILE), set "
                          "G2P_PI, or write pi = \"tcp://HOST:PORT\" in ~/.config/g2p/config.toml")
    keys_dir = args.keys or default_keys()
    if not pi.startswith("@"):
        endpoint = parse_endpoint(pi, "--pi", bind=False).text
        keys = None if args.insecure else load_client_keys(keys_dir, args.pi_key)
        return Connection(endpoint, keys)
    ready = read_ready_file(Path(pi[1:]))
    endpoint = parse_endpoint(ready["endpoint"], f"--pi {pi} (its endpoint)", bind=False).text
    if ready["public_key"] is None:
        if not args.insecure:
            print(f"g2p: {pi[1:]}: the daemon serves without CURVE; connecting without keys",
                  file=sys.stderr)
        return Connection(endpoint, None)
    if args.insecure:
        raise ConfigError(f"--insecure with --pi {pi}: that daemon requires CURVE (its ready file "
                          "holds its public key); leave --insecure out")
    if args.pi_key is not None:
        return Connection(endpoint, load_client_keys(keys_dir, args.pi_key))
    host = load_client_keys(keys_dir, None, need_daemon_key=False)
    return Connection(endpoint, ClientKeys(host.public, host.secret,
                                           ready["public_key"].encode()))


def read_ready_file(path: Path) -> dict[str, Any]:
    """A daemon's ready file: {"endpoint": str, "public_key": str or null, …}."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise RigUnavailable(f"--pi @{path}: no such ready file (a daemon writes it once it "
                             "serves: `g2p-pi serve --ready-file FILE`)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RigUnavailable(f"--pi @{path}: not a daemon's ready file ({exc})") from None
    if not (isinstance(data, dict) and isinstance(data.get("endpoint"), str)
            and (data.get("public_key") is None or isinstance(data.get("public_key"), str))):
        raise RigUnavailable(f"--pi @{path}: not a daemon's ready file (no endpoint)")
    return data


def connect(args: Any, *, retries: int = 3) -> RigClient:
    """A client for the daemon `args` name, with CURVE keys unless it serves without.
    Commands that report on the daemon (status, monitor) use retries=0: a dead daemon is
    news at once."""
    connection = resolve(args)
    return RigClient(connection.endpoint, connection.keys, timeout_s=args.timeout,
                     retries=retries)


def connection_argv(args: Any) -> list[str]:
    """The connection options of `args` as command-line words, as they were given (for a
    command a hint prints: a resume, a clear-estop); none when the defaults named them."""
    words = [] if args.pi is None else ["--pi", args.pi]
    if args.insecure:
        words.append("--insecure")
    if args.keys is not None:
        words += ["--keys", str(args.keys)]
    if args.pi_key is not None:
        words += ["--pi-key", str(args.pi_key)]
    return words


def add_yes_arg(parser: argparse.ArgumentParser) -> None:
    """--yes: do not ask the operator for what the rig cannot do (host_learner/operator.py)."""
    parser.add_argument("--yes", action="store_true",
                        help="on a rig without scenes, do not ask the operator to move the "
                             "carriage between the air and the belt (it is set by other means)")
