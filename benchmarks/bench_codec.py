"""Codec cost per frame: encode a torque command, decode a feedback frame (measured, not asserted).

Run: python benchmarks/bench_codec.py   (prints and returns a dict; median of RUNS runs)
The baseline is a bare struct pack/unpack of the same layout measured in the same run, so the
ratio says what the codec adds (range checks, CRC, counter, object construction).
"""

from __future__ import annotations

import statistics
import struct
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from smcd.protocol import JointMapping, make_controller, make_drive  # noqa: E402

RUNS = 7
NUMBER = 20_000


def _per_frame_us(stmt, number: int = NUMBER, runs: int = RUNS) -> float:
    times = timeit.repeat(stmt, number=number, repeat=runs)
    return statistics.median(times) / number * 1e6


def run(runs: int = RUNS, number: int = NUMBER) -> dict[str, float | int]:
    nodes = list(range(6))
    sc, sd = make_controller("smcd", nodes), make_drive("smcd", nodes)
    m = JointMapping(9.0, -1, 0.3)
    oc, od = make_controller("odrive", nodes, [m] * 6), make_drive("odrive", nodes, [m] * 6)

    fb_frames = [sd.encode_feedback(3, 0.1 * k, -0.01 * k, 1) for k in range(16)]
    od_frame = od.encode_feedback(3, 1.2, -0.4)
    it = iter(range(1 << 62))

    def smcd_decode():  # frames in counter order: the counter check stays on its accept path
        return sc.decode(fb_frames[next(it) & 15])

    bare = struct.Struct("<hBB")
    bare_fb = struct.Struct("<ihBB")
    raw = fb_frames[0].data
    result: dict[str, float | int] = {
        "runs": runs,
        "frames_per_run": number,
        "baseline_struct_pack_us": _per_frame_us(lambda: bare.pack(1234, 0x11, 0x5A), number, runs),
        "baseline_struct_unpack_us": _per_frame_us(lambda: bare_fb.unpack(raw), number, runs),
        "smcd_encode_torque_us": _per_frame_us(lambda: sc.encode_torque(3, 12.34), number, runs),
        "smcd_decode_feedback_us": _per_frame_us(smcd_decode, number, runs),
        "odrive_encode_torque_us": _per_frame_us(lambda: oc.encode_torque(3, 12.34), number, runs),
        "odrive_decode_feedback_us": _per_frame_us(lambda: oc.decode(od_frame), number, runs),
    }
    result.update(_cia402(runs, number))
    result["smcd_encode_torque_vs_baseline"] = (
        result["smcd_encode_torque_us"] / result["baseline_struct_pack_us"]
    )
    result["smcd_decode_feedback_vs_baseline"] = (
        result["smcd_decode_feedback_us"] / result["baseline_struct_unpack_us"]
    )
    return result


def _cia402(runs: int, number: int) -> dict[str, float]:
    """The CiA 402 cycle's codec (struct from the PDO layout table) beside canopen's own PDO
    decoding of the same TPDO1 (a RemoteNode's map, mapped as the daemon's start-up maps
    it): what decoding the feedback through canopen in the loop would cost."""
    cc = make_controller("cia402", [1, 2])
    cd = make_drive("cia402", [1, 2])
    frame = cd.encode_feedback(0, 0.5, -1.25)
    out = {"cia402_encode_torque_us": _per_frame_us(lambda: cc.encode_torque(0, 12.34),
                                                    number, runs),
           "cia402_decode_feedback_us": _per_frame_us(lambda: cc.decode(frame), number, runs)}
    try:
        import canopen
    except ImportError:  # the cia402 extra is not installed
        return out
    from smcd.protocol.cia402 import EDS_PATH
    from smcd.protocol.cia402.profile import TPDO1

    node = canopen.RemoteNode(1, str(EDS_PATH))
    canopen.Network().add_node(node)
    node.tpdo.read(from_od=True)
    pdo = node.tpdo[1]
    pdo.clear()
    for index in TPDO1.indices():
        pdo.add_variable(index)
    pdo.enabled = True
    pdo.cob_id = frame.arbitration_id
    variables = list(pdo)

    def canopen_decode():
        pdo.on_message(frame.arbitration_id, frame.data, 0.0)
        return [v.raw for v in variables]

    assert canopen_decode() == list(TPDO1.struct().unpack(frame.data))
    out["cia402_canopen_pdo_decode_us"] = _per_frame_us(canopen_decode, number, runs)
    return out


def main() -> dict[str, float | int]:
    result = run()
    width = max(map(len, result))
    for key, value in result.items():
        text = f"{value:.3f}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {text}")
    return result


if __name__ == "__main__":
    main()
