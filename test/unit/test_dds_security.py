"""The Fast DDS library of the PyPI ROS wheels has no DDS Security plugins (so SROS2 cannot work here).

README ("Security") and docs/ros_interface.md say that DDS Security (SROS2: authentication,
access control, encryption) is out of reach with the PyPI wheels, and that a DDS domain is
therefore one trust zone. This test checks the premise: the wheel's ``libfastrtps.so*`` does
not contain the names of the builtin security plugins (``DDS:Auth:PKI-DH``,
``DDS:Crypto:AES-GCM-GMAC``), which a Fast DDS built with ``-DSECURITY=ON`` carries.

The day a wheel with security lands, this test fails: then the docs must change (describe
``ROS_SECURITY_ENABLE`` / enclaves as usable here and test them) and this test with them.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

PLUGIN_NAMES = (b"DDS:Auth:PKI-DH", b"DDS:Crypto:AES-GCM-GMAC", b"builtin.PKI-DH", b"builtin.AES-GCM-GMAC")


def _fastrtps_libraries() -> list[Path]:
    """Every distinct ``libfastrtps.so*`` file of the environment (symlinks resolved)."""
    roots = {Path(sys.prefix), Path(sys.prefix) / "lib"}
    found = {p.resolve() for root in roots for p in root.glob("**/libfastrtps.so*") if p.is_file()}
    return sorted(found)


def test_the_wheels_fast_dds_has_no_security_plugins() -> None:
    libraries = _fastrtps_libraries()
    if not libraries:
        pytest.fail(f"no libfastrtps.so* under {sys.prefix}: are the ROS wheels installed (scripts/setup.sh)?")
    for path in libraries:
        data = path.read_bytes()
        present = [name.decode() for name in PLUGIN_NAMES if name in data]
        assert not present, (
            f"{path} has the DDS Security plugins {present}: SROS2 may work with these wheels now; "
            "update README (Security) and docs/ros_interface.md, then this test"
        )
