"""Talks to a Protocol 2.0 bus with the official ROBOTIS Python SDK (`dynamixel-sdk`) and
prints what the SDK sees as JSON, so softspin's bus emulator is checked against a client it
did not write (`recorder/rig/tests/emulated_bus/sdk.rs` runs it and compares).

Usage: dynamixel_sdk_check.py PORT --baud 57600 --ids 0,1,2,3,4,5 --mode healthy|faults

healthy: ping, read1/2/4ByteTxRx, write1/4ByteTxRx, an EEPROM write with torque on (the
         access error), a write whose data needs byte stuffing, GroupSyncWrite of goal
         position, GroupSyncRead of present position and of the 126..136 span, reboot.
faults:  ping and read of hardware error status per id, and sync reads, reporting the
         communication result and the error byte as the SDK gives them.
"""

import argparse
import json
import sys
import time

from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    ERRBIT_ALERT,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

ADDR_MODEL = 0
ADDR_FIRMWARE = 6
ADDR_OPERATING_MODE = 11
ADDR_TORQUE = 64
ADDR_LED = 65
ADDR_HW_ERROR = 70
ADDR_PROFILE_VELOCITY = 112
ADDR_GOAL = 116
ADDR_CURRENT = 126
ADDR_POSITION = 132
ADDR_VOLTAGE = 144
ADDR_TEMPERATURE = 146


def outcome(ph, result, error, value=None):
    """One transfer as the SDK reports it."""
    out = {
        "result": result,
        "result_text": ph.getTxRxResult(result),
        "error": error,
        "error_text": ph.getRxPacketError(error),
    }
    if value is not None:
        out["value"] = value
    return out


def signed32(v):
    return v - (1 << 32) if v >= (1 << 31) else v


def healthy(port, ph, ids):
    report = {"ping": {}, "read": {}, "write": {}}
    for i in ids:
        model, result, error = ph.ping(port, i)
        report["ping"][i] = outcome(ph, result, error, model)
        reads = {}
        for name, fn, addr in [
            ("model_number", ph.read2ByteTxRx, ADDR_MODEL),
            ("firmware", ph.read1ByteTxRx, ADDR_FIRMWARE),
            ("operating_mode", ph.read1ByteTxRx, ADDR_OPERATING_MODE),
            ("present_position", ph.read4ByteTxRx, ADDR_POSITION),
            ("input_voltage", ph.read2ByteTxRx, ADDR_VOLTAGE),
            ("temperature", ph.read1ByteTxRx, ADDR_TEMPERATURE),
        ]:
            value, result, error = fn(port, i, addr)
            reads[name] = outcome(ph, result, error, value)
        report["read"][i] = reads
        writes = {}
        result, error = ph.write1ByteTxRx(port, i, ADDR_LED, 1)
        writes["led"] = outcome(ph, result, error)
        result, error = ph.write4ByteTxRx(port, i, ADDR_PROFILE_VELOCITY, 100 + i)
        writes["profile_velocity"] = outcome(ph, result, error)
        result, error = ph.write1ByteTxRx(port, i, ADDR_TORQUE, 1)
        writes["torque_on"] = outcome(ph, result, error)
        # EEPROM with torque on: the servo answers with the access error (7).
        result, error = ph.write1ByteTxRx(port, i, ADDR_OPERATING_MODE, 4)
        writes["eeprom_with_torque_on"] = outcome(ph, result, error)
        report["write"][i] = writes

    # Data containing FF FF FD is byte-stuffed both ways.
    stuffed = 0x00FDFFFF
    result, error = ph.write4ByteTxRx(port, ids[0], ADDR_PROFILE_VELOCITY, stuffed)
    value, r2, e2 = ph.read4ByteTxRx(port, ids[0], ADDR_PROFILE_VELOCITY)
    report["stuffing"] = {
        "write": outcome(ph, result, error),
        "read": outcome(ph, r2, e2, value),
    }

    goals = {i: 2048 + 10 * i + 1 for i in ids}
    sync_write = GroupSyncWrite(port, ph, ADDR_GOAL, 4)
    for i in ids:
        g = goals[i]
        sync_write.addParam(i, [g & 0xFF, (g >> 8) & 0xFF, (g >> 16) & 0xFF, (g >> 24) & 0xFF])
    report["sync_write"] = {"result": sync_write.txPacket(), "goals": goals}

    time.sleep(0.3)  # the emulated servos reach their goals (3000 ticks/s)
    positions = GroupSyncRead(port, ph, ADDR_POSITION, 4)
    for i in ids:
        positions.addParam(i)
    result = positions.txRxPacket()
    report["sync_read_position"] = {
        "result": result,
        "values": {
            i: signed32(positions.getData(i, ADDR_POSITION, 4))
            for i in ids
            if positions.isAvailable(i, ADDR_POSITION, 4)
        },
    }
    span = GroupSyncRead(port, ph, ADDR_CURRENT, 10)
    for i in ids:
        span.addParam(i)
    result = span.txRxPacket()
    report["sync_read_span"] = {
        "result": result,
        "position": {
            i: signed32(span.getData(i, ADDR_POSITION, 4))
            for i in ids
            if span.isAvailable(i, ADDR_POSITION, 4)
        },
        "current": {
            i: span.getData(i, ADDR_CURRENT, 2) for i in ids if span.isAvailable(i, ADDR_CURRENT, 2)
        },
    }
    result, error = ph.reboot(port, ids[-1])
    value, r2, e2 = ph.read1ByteTxRx(port, ids[-1], ADDR_TORQUE)
    report["reboot"] = {"reboot": outcome(ph, result, error), "torque_after": outcome(ph, r2, e2, value)}
    return report


def faults(port, ph, ids):
    report = {"ping": {}, "hardware_error": {}}
    for i in ids:
        model, result, error = ph.ping(port, i)
        report["ping"][i] = outcome(ph, result, error, model)
        value, result, error = ph.read1ByteTxRx(port, i, ADDR_HW_ERROR)
        report["hardware_error"][i] = outcome(ph, result, error, value)
    # Group sync reads over each pair (first id, other id): the SDK's result for the group.
    report["sync_read"] = {}
    for i in ids[1:]:
        group = GroupSyncRead(port, ph, ADDR_POSITION, 4)
        group.addParam(ids[0])
        group.addParam(i)
        report["sync_read"][i] = {"result": group.txRxPacket()}
        # The same sync read taken reply by reply, for the error bytes (GroupSyncRead drops them).
        result = ph.syncReadTx(port, ADDR_POSITION, 4, [ids[0], i], 2, False)
        replies = []
        if result == COMM_SUCCESS:
            for j in (ids[0], i):
                data, r, e = ph.readRx(port, j, 4)
                replies.append({"id": j, **outcome(ph, r, e)})
        report["sync_read"][i]["replies"] = replies
    return report


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("port")
    parser.add_argument("--baud", type=int, default=57600)
    parser.add_argument("--ids", default="0,1,2,3,4,5")
    parser.add_argument("--mode", choices=["healthy", "faults"], default="healthy")
    args = parser.parse_args()
    ids = [int(x) for x in args.ids.split(",")]

    port = PortHandler(args.port)
    if not port.openPort():
        print(json.dumps({"error": f"cannot open {args.port}"}))
        return 1
    if not port.setBaudRate(args.baud):
        print(json.dumps({"error": f"cannot set {args.baud} baud"}))
        return 1
    ph = PacketHandler(2.0)
    report = healthy(port, ph, ids) if args.mode == "healthy" else faults(port, ph, ids)
    report["constants"] = {
        "COMM_SUCCESS": COMM_SUCCESS,
        "COMM_RX_TIMEOUT": COMM_RX_TIMEOUT,
        "COMM_RX_CORRUPT": COMM_RX_CORRUPT,
        "ERRBIT_ALERT": ERRBIT_ALERT,
    }
    port.closePort()
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
