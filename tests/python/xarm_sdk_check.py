#!/usr/bin/env python3
"""Drives the xArm controller emulator with the official UFactory client (`xarm-python-sdk`,
pinned in scripts/requirements.txt) and prints, as JSON, what the SDK saw.

The SDK has no argument for its ports: `XArmAPI` connects to the fixed XCONF ports (502 for
commands, 30003 for the real report stream with report_type='real') and picks its report
parser from the port number. So that the emulator can listen on ephemeral loopback ports,
this script gives the SDK's socket module a `socket` class whose `connect` maps 502 and 30003
to the emulator's ports; the SDK's own code runs unchanged otherwise.

Usage: xarm_sdk_check.py --port P --report-port R [--mode basic|error]
"""

import argparse
import json
import socket
import sys
import time
import types

import xarm
import xarm.core.comm.socket_port as socket_port
from xarm.wrapper import XArmAPI


def patch_ports(command_port, report_port):
    mapping = {502: command_port, 30003: report_port}

    class MappedSocket(socket.socket):
        def connect(self, address):
            if isinstance(address, tuple):
                host, port = address[0], address[1]
                address = (host, mapping.get(port, port))
            return super().connect(address)

    shim = types.ModuleType('socket')
    shim.__dict__.update(socket.__dict__)
    shim.socket = MappedSocket
    socket_port.socket = shim


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--port', type=int, required=True)
    ap.add_argument('--report-port', type=int, required=True)
    ap.add_argument('--mode', default='basic')
    args = ap.parse_args()
    patch_ports(args.port, args.report_port)
    out = {'sdk_version': xarm.__version__}
    arm = XArmAPI('127.0.0.1', report_type='real', forbid_uds=True, check_robot_sn=False)
    try:
        # Wait until the SDK has parsed a report frame: the emulator starts at (300, 0, 300).
        deadline = time.monotonic() + 3
        while [round(v, 3) for v in arm.position[:3]] != [300, 0, 300]:
            if time.monotonic() > deadline:
                break
            time.sleep(0.02)
        out['first_report_position'] = list(arm.position)
        out['report_state'] = arm.state
        out['connected'] = arm.connected
        out['version'] = arm.version
        out['version_number'] = list(arm.version_number)
        out['initial_state'] = arm.get_state()
        out['get_err_warn_code_initial'] = arm.get_err_warn_code()
        out['motion_enable'] = arm.motion_enable(enable=True)
        out['set_mode'] = arm.set_mode(0)
        out['set_state'] = arm.set_state(state=0)
        time.sleep(0.1)
        out['state_after_set_state'] = arm.get_state()
        if args.mode == 'basic':
            t0 = time.monotonic()
            out['set_position'] = arm.set_position(x=300, y=50, z=250, roll=180, pitch=0, yaw=0,
                                                   speed=250, mvacc=2000, wait=True, timeout=5)
            out['set_position_s'] = time.monotonic() - t0
            out['get_position'] = arm.get_position(is_radian=False)
            out['report_position'] = list(arm.position)
            out['state_after_move'] = arm.get_state()
            out['set_state_stop'] = arm.set_state(state=4)
            time.sleep(0.05)
            out['state_after_stop'] = arm.get_state()
        else:
            # The Rust side injects error 22 when it reads this line.
            print('READY', flush=True)
            sys.stdin.readline()
            time.sleep(0.1)
            out['get_err_warn_code_error'] = arm.get_err_warn_code()
            out['error_code_property'] = arm.error_code
            out['has_err_warn'] = arm.has_err_warn
            out['clean_error'] = arm.clean_error()
            out['get_err_warn_code_cleaned'] = arm.get_err_warn_code()
            out['motion_enable_again'] = arm.motion_enable(enable=True)
            out['set_state_again'] = arm.set_state(state=0)
            time.sleep(0.05)
            out['state_recovered'] = arm.get_state()
    finally:
        arm.disconnect()
    print(json.dumps(out), flush=True)


if __name__ == '__main__':
    main()
