"""The belt's wire protocol, its host link and an emulator of the belt firmware.

A standalone package (it does not import wearaid) so that a firmware author can read it on its
own: ``PROTOCOL.md`` is the specification, ``vectors.json`` its test vectors,
:mod:`firmware_bridge.protocol` the one implementation of framing and messages,
:mod:`firmware_bridge.link` the host side (:class:`~firmware_bridge.link.BeltLink`),
:mod:`firmware_bridge.emulator` the reference firmware on a pty and
:mod:`firmware_bridge.spawn` a helper that runs it as a subprocess.
"""

from pathlib import Path

#: The folder holding PROTOCOL.md and vectors.json.
PACKAGE_DIR = Path(__file__).resolve().parent
VECTORS_PATH = PACKAGE_DIR / "vectors.json"
SPEC_PATH = PACKAGE_DIR / "PROTOCOL.md"
