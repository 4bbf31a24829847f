"""Commercial CANopen sensors on the bench: CiA 406 encoders (nodes 1, 2) and CiA 404 load
cell amplifiers (nodes 3, 4), configured from their EDS files with the ``canopen`` package.

Sans-IO: :func:`load_nodes` reads each node's EDS into a ``canopen`` object dictionary and its
TPDO1 configuration from it (``PdoMaps.read(from_od=True)``: COB-ID 1800h sub 1, event timer
1800h sub 5, mapping 1A00h); :class:`CanopenNode` decodes a TPDO with canopen's own PDO map (the
variables' types are the dictionary's) and encodes one the same way (the emulator). The
objects used (docs/can_bench.md lists them):

* every node: 1000h device type (profile 406 or 404 in its low 16 bits, checked against the
  bench node's kind), 1017h producer heartbeat time, 1800h/1A00h TPDO1;
* CiA 406 encoder: 6004h position value (UNSIGNED32, steps within one revolution), 6001h
  measuring units per revolution, 6200h cyclic timer. The joint angle is
  ``position * 360 / units per revolution``, wrapped to (-180, 180] deg;
* CiA 404 load cell: 9130h sub 1 AI input process value (INTEGER32, in newtons with 6132h
  sub 1 AI decimal digits), 6150h sub 1 AI status (bit 0 not valid, bit 1 positive and bit 2
  negative overload: the value is out of range).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import firmware_protocol
from firmware_protocol.database import NODES, NodeKind

#: the EDS files of the emulated sensors (shipped with the protocol, as bench.dbc is)
EDS_DIR = Path(firmware_protocol.__file__).resolve().parent / "canopen"
ENCODER_EDS = EDS_DIR / "bench_encoder_cia406.eds"
LOAD_CELL_EDS = EDS_DIR / "bench_loadcell_cia404.eds"
DEFAULT_EDS = {1: ENCODER_EDS, 2: ENCODER_EDS, 3: LOAD_CELL_EDS, 4: LOAD_CELL_EDS}

#: CiA 301: NMT command frame id and commands; heartbeat states
NMT_ID, EMCY_BASE_ID, TPDO1_BASE_ID, HEARTBEAT_BASE_ID = 0x000, 0x080, 0x180, 0x700
NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL = 0x01, 0x02, 0x80
BOOT_UP, STOPPED, OPERATIONAL, PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F
PROFILE = {NodeKind.ENCODER: 406, NodeKind.LOAD_CELL: 404}
POSITION, AI_PV, AI_STATUS = (0x6004, 0), (0x9130, 1), (0x6150, 1)
AI_OVERLOAD_BITS = 0x06


class CanopenConfigError(ValueError):
    """An EDS file does not describe what the bench node needs."""


def _default(od, index: int, subindex: int | None = None):
    try:
        obj = od[index] if subindex is None else od[index][subindex]
    except KeyError:
        return None
    return obj.value if getattr(obj, "value", None) is not None else obj.default


@dataclass
class CanopenNode:
    """One bench node as a CANopen device: its TPDO1 map and how to turn it into SI values."""

    node_id: int
    kind: NodeKind
    eds: Path
    pdo: object                  # canopen.pdo.PdoMap (TPDO1), decodes and encodes per the OD
    data_period_s: float | None
    heartbeat_period_s: float | None
    units_per_rev: int = 0       # encoders (6001h)
    decimal_digits: int = 0      # load cells (6132h sub 1)

    def __post_init__(self):
        names = {(v.index, v.subindex): v for v in self.pdo.map}
        wanted = [POSITION] if self.kind is NodeKind.ENCODER else [AI_PV, AI_STATUS]
        missing = [f"{i:04X}h sub {s}" for i, s in wanted if (i, s) not in names and not (s == 0 and (i, 0) in names)]
        if missing:
            raise CanopenConfigError(f"{self.eds.name}: node {self.node_id}'s TPDO1 (1A00h) does not map "
                                     + ", ".join(missing))
        self._vars = [names.get(k) or names.get((k[0], 0)) for k in wanted]
        self.length = len(self.pdo.data)

    @property
    def cob_id(self) -> int:
        return self.pdo.cob_id

    def decode(self, data, t_s: float) -> tuple[float, bool, int]:
        """A received TPDO -> (value: joint angle in deg or force in N, in range, raw status)."""
        self.pdo.on_message(self.pdo.cob_id, bytearray(data), t_s)   # canopen fills its map variables
        if self.kind is NodeKind.ENCODER:
            steps = self._vars[0].raw % self.units_per_rev
            if 2 * steps > self.units_per_rev:   # past half a turn: a negative angle
                steps -= self.units_per_rev
            return steps * 360.0 / self.units_per_rev, True, 0
        status = self._vars[1].raw
        return self._vars[0].raw / 10 ** self.decimal_digits, not status & AI_OVERLOAD_BITS, status

    def encode(self, value: float, status: int = 0) -> bytes:
        """A TPDO carrying ``value`` (deg or N), through canopen's map (the emulator's side)."""
        # raw = round(value / resolution), as cantools quantises the bench protocol's signals
        if self.kind is NodeKind.ENCODER:
            self._vars[0].raw = round(value / (360.0 / self.units_per_rev)) % self.units_per_rev
        else:
            self._vars[0].raw = round(value / 10.0 ** -self.decimal_digits)
            self._vars[1].raw = status
        return bytes(self.pdo.data)


def load_nodes(eds: dict[int, str | Path] | None = None) -> dict[int, CanopenNode]:
    """Each bench node configured from its EDS (default: the ones in firmware_protocol/canopen)."""
    import canopen

    paths = dict(DEFAULT_EDS)
    paths.update({int(k): Path(v) for k, v in (eds or {}).items()})
    network = canopen.Network()    # no bus: canopen is used for its dictionary and PDO maps
    nodes = {}
    for nid, path in paths.items():
        if nid not in NODES:
            raise CanopenConfigError(f"there is no bench node {nid}; nodes are {sorted(NODES)}")
        if not Path(path).exists():
            raise CanopenConfigError(f"EDS file {path} for node {nid} does not exist")
        try:
            remote = network.add_node(nid, str(path))
            remote.tpdo.read(from_od=True)
        except Exception as exc:   # canopen's EDS parser raises what configparser and int() raise
            raise CanopenConfigError(f"cannot read EDS file {path} for node {nid}: {exc}") from None
        od = remote.object_dictionary
        kind = NODES[nid].kind
        device_type = _default(od, 0x1000) or 0
        if device_type & 0xFFFF != PROFILE[kind]:
            raise CanopenConfigError(f"{Path(path).name}: device type 0x{device_type:08X} is not CiA "
                                     f"{PROFILE[kind]}, which node {nid} ({NODES[nid].role}) needs")
        pdo = remote.tpdo[1]
        timer_ms = pdo.event_timer or (_default(od, 0x6200) if kind is NodeKind.ENCODER else None)
        heartbeat_ms = _default(od, 0x1017)
        node = CanopenNode(nid, kind, Path(path), pdo, timer_ms / 1000.0 if timer_ms else None,
                           heartbeat_ms / 1000.0 if heartbeat_ms else None,
                           units_per_rev=int(_default(od, 0x6001) or 0) if kind is NodeKind.ENCODER else 0,
                           decimal_digits=int(_default(od, 0x6132, 1) or 0) if kind is NodeKind.LOAD_CELL else 0)
        if kind is NodeKind.ENCODER and node.units_per_rev <= 0:
            raise CanopenConfigError(f"{Path(path).name}: 6001h measuring units per revolution must be > 0")
        nodes[nid] = node
    return nodes
