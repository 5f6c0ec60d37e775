"""The PiPER CAN frame codec of `cofreed`, byte for byte (the same Rust code).

Encoders return a list of ``(can_id, bytes)``; `decode` turns one arm -> host frame into a
dict. Decode a candump log::

    import re
    from cofree import piper
    for line in open("can0.log"):
        m = re.match(r"\\(.*\\) \\S+ ([0-9A-F]+)#([0-9A-F]*)", line)
        if m:
            print(piper.decode(int(m[1], 16), bytes.fromhex(m[2])))
"""

from ._native import piper as _p

encode_joint_targets = _p.encode_joint_targets
encode_gripper = _p.encode_gripper
encode_motion_ctrl2 = _p.encode_motion_ctrl2
encode_enable = _p.encode_enable
decode = _p.decode


def encode_emergency_stop(code: int) -> list[tuple[int, bytes]]:
    """0x150 quick stop: ``0x01`` stop (the arm sinks slowly), ``0x02`` resume (clears errors
    and drops motor power at once)."""
    return _p.encode_emergency_stop(code)


__all__ = [
    "encode_joint_targets",
    "encode_gripper",
    "encode_motion_ctrl2",
    "encode_enable",
    "encode_emergency_stop",
    "decode",
]
