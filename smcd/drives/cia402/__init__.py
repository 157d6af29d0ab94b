"""CiA 402 servo drives over CANopen, on the `canopen` library (the `cia402` extra).

`Cia402Drive` plays one drive on a canopen `LocalNode` and `Cia402Stack` the emulator's set
of them; `Cia402Master` configures and starts drives through canopen `RemoteNode`s (the
daemon's start-up, `startup.configure`); `bridge` puts canopen on a bus it does not own. The
pure part (state machine, scaling, the EDS, the PDO layout and the cyclic codec) is
`smcd.protocol.cia402`. Importing this package does not
import canopen; building either class does, through `smcd.errors.require`.
"""

from __future__ import annotations

from .drive import Cia402Drive
from .master import Cia402Master

__all__ = ["Cia402Drive", "Cia402Master"]
