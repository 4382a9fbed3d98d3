#!/usr/bin/python3
"""Fake BlueZ for the btleplug driver tests: on the bus in DBUS_SYSTEM_BUS_ADDRESS, where a
python3-dbusmock `bluez5` template server runs, add an adapter, a WT9011DCL-BT50 and its GATT
objects (service 0xFFE5, notify 0xFFE4, write 0xFFE9, on the 9a34fb base some units use).

The write characteristic answers `FF AA` commands like the sensor: rate (0x03), bandwidth (0x1F)
and register reads (0x27) with a `55 71` reply as a notification. StartNotify streams `55 61`
frames, 1-4 per notification, every FAKE_BLE_PERIOD_MS, FAKE_BLE_FRAMES in all, each with its
counter in the yaw field; then the device reports Connected = False (link lost).

Every mocked interface has at least one method (bluez-async rejects dbusmock's introspection
XML otherwise: "duplicate field `interface`").
"""
import sys
import time

import dbus

ADDR = "F0:0D:CA:FE:00:67"
BASE = "-0000-1000-8000-00805f9a34fb"
GATT_CHAR = "org.bluez.GattCharacteristic1"
MOCK = "org.freedesktop.DBus.Mock"

bus = dbus.SystemBus()
for _ in range(100):
    if bus.name_has_owner("org.bluez"):
        break
    time.sleep(0.05)
else:
    sys.exit("fake_bluez: org.bluez never appeared")

root = bus.get_object("org.bluez", "/")
root.AddAdapter("hci0", "rig-test", dbus_interface="org.bluez.Mock")
dev_path = root.AddDevice("hci0", ADDR, "WT901BLE67", dbus_interface="org.bluez.Mock")
dev = bus.get_object("org.bluez", dev_path)
dev.UpdateProperties("org.bluez.Device1", {"Name": dbus.String("WT901BLE67"), "ServicesResolved": dbus.Boolean(True)}, dbus_interface=MOCK)

svc = dev_path + "/service000c"
notify = svc + "/char000d"
write = svc + "/char0010"

root.AddObject(svc, "org.bluez.GattService1", {
    "UUID": dbus.String("0000ffe5" + BASE.replace("9b34fb", "9a34fb")),
    "Primary": dbus.Boolean(True),
    "Device": dbus.ObjectPath(dev_path),
    "Includes": dbus.Array([], signature="o"),
}, [("Dummy", "", "", "")], dbus_interface=MOCK)

START_NOTIFY = """
import os, struct, math
from gi.repository import GLib
import dbus
self.props['org.bluez.GattCharacteristic1']['Notifying'] = True
total = int(os.environ.get('FAKE_BLE_FRAMES', '2000'))
period = int(os.environ.get('FAKE_BLE_PERIOD_MS', '10'))
state = {'k': 0, 'n': 0}
dev = objects['%(dev)s']
def tick(self=self, state=state, dev=dev, total=total, dbus=dbus, math=math, struct=struct):
    count = 1 + state['n'] %% 4
    state['n'] += 1
    data = b''
    for _ in range(count):
        k = state['k']
        if k >= total:
            break
        t = k / 198.6
        z = 1.0 + 0.82 * math.sin(2 * math.pi * 29.17 * t)
        raw = max(-32768, min(32767, int(round(z / 16.0 * 32768))))
        data += bytes([0x55, 0x61]) + struct.pack('<9h', 0, 0, raw, 0, 0, 0, 0, 0, k & 0x7FFF)
        state['k'] = k + 1
    if data:
        self.EmitSignal('org.freedesktop.DBus.Properties', 'PropertiesChanged', 'sa{sv}as',
                        ['org.bluez.GattCharacteristic1', {'Value': dbus.Array(data, signature='y', variant_level=1)}, []])
    if state['k'] >= total:
        dev.props['org.bluez.Device1']['Connected'] = False
        dev.connected = False
        dev.EmitSignal('org.freedesktop.DBus.Properties', 'PropertiesChanged', 'sa{sv}as',
                       ['org.bluez.Device1', {'Connected': dbus.Boolean(False, variant_level=1)}, []])
        return False
    return True
GLib.timeout_add(period, tick)
""" % {"dev": dev_path}

root.AddObject(notify, GATT_CHAR, {
    "UUID": dbus.String("0000ffe4" + BASE.replace("9b34fb", "9a34fb")),
    "Service": dbus.ObjectPath(svc),
    "Value": dbus.Array([], signature="y"),
    "Notifying": dbus.Boolean(False),
    "Flags": dbus.Array(["notify"], signature="s"),
}, [
    ("StartNotify", "", "", START_NOTIFY),
    ("StopNotify", "", "", "self.props['org.bluez.GattCharacteristic1']['Notifying'] = False"),
    ("ReadValue", "a{sv}", "ay", "ret = dbus.Array([], signature='y')"),
], dbus_interface=MOCK)

WRITE_VALUE = """
import struct
import dbus
d = bytes(args[0])
n = objects['%(notify)s']
regs = getattr(n, 'regs', None)
if regs is None:
    regs = {0x03: 0x06, 0x1F: 0x04, 0x40: 2350, 0x64: 395, 0x2E: 0x1234, 0x2F: 7}
    n.regs = regs
if len(d) >= 5 and d[0] == 0xFF and d[1] == 0xAA:
    reg, lo = d[2], d[3]
    if reg in (0x03, 0x1F):
        regs[reg] = lo
    elif reg == 0x27:
        vals = []
        for i in range(4):
            vals.append(regs.get(lo + i, 0))
        frame = bytes([0x55, 0x71, lo, 0]) + struct.pack('<4h', *vals) + bytes(8)
        n.EmitSignal('org.freedesktop.DBus.Properties', 'PropertiesChanged', 'sa{sv}as',
                     ['org.bluez.GattCharacteristic1', {'Value': dbus.Array(frame, signature='y', variant_level=1)}, []])
""" % {"notify": notify}

root.AddObject(write, GATT_CHAR, {
    "UUID": dbus.String("0000ffe9" + BASE.replace("9b34fb", "9a34fb")),
    "Service": dbus.ObjectPath(svc),
    "Value": dbus.Array([], signature="y"),
    "Notifying": dbus.Boolean(False),
    "Flags": dbus.Array(["write-without-response", "write"], signature="s"),
}, [
    ("WriteValue", "aya{sv}", "", WRITE_VALUE),
    ("ReadValue", "a{sv}", "ay", "ret = dbus.Array([], signature='y')"),
], dbus_interface=MOCK)
print(dev_path, flush=True)
