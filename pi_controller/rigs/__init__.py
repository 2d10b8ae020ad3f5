"""Rigs by name, loaded lazily so that the Pi never imports MuJoCo and a laptop never imports lgpio.

Each entry maps a name to "module:factory"; the factory takes a config mapping
(the `[rig]` table of the daemon's TOML, minus `name`) and a seed.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from pi_controller.errors import UnknownRigError
from pi_controller.rig import Rig

RIGS: dict[str, str] = {
    "fake": "pi_controller.rigs.fake:FakeRig.from_config",
    "hardware": "pi_controller.rigs.hardware:HardwareRig.from_config",
    "replay": "pi_controller.rigs.replay:ReplayRig.from_config",
    "sim": "sim_bridge.sim_rig:SimRig.from_config",
}


def create_rig(name: str, config: Mapping[str, Any] | None = None, *, seed: int = 0) -> Rig:
    """Build the rig registered as `name`; an unknown name is a ConfigError naming `rig.name`."""
    try:
        target = RIGS[name]
    except KeyError:
        known = ", ".join(sorted(RIGS))
        raise UnknownRigError(f"rig.name: unknown rig {name!r} (known: {known})") from None
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise UnknownRigError(
            f"rig.name: rig {name!r} is not installed here ({exc}); install the matching extra"
        ) from exc
    factory: Any = module
    for part in attr.split("."):
        factory = getattr(factory, part)
    rig: Rig = factory(dict(config or {}), seed=seed)
    return rig
