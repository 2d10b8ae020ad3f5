"""protocol.versions: the one helper that names the software a record was made with."""

from __future__ import annotations

import platform
from importlib import metadata

from protocol.versions import software_versions


def test_names_python_and_each_installed_distribution_and_leaves_out_the_missing() -> None:
    versions = software_versions(("numpy", "msgpack", "no-such-distribution-g2p"))
    assert versions == {
        "python": platform.python_version(),
        "numpy": metadata.version("numpy"),
        "msgpack": metadata.version("msgpack"),
    }
