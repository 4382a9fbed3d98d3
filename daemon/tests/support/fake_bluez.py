#!/usr/bin/python3
"""Fake BlueZ for the btleplug driver tests, client side: on the bus in DBUS_SYSTEM_BUS_ADDRESS,
where a python3-dbusmock `bluez5` template server runs, load wt9011_gatt.py (beside this file)
into the server with the mock's AddTemplate: an adapter, a WT9011DCL-BT50 and its GATT objects,
as the JSON parameters in argv[1] say (see wt9011_gatt.py), once org.bluez belongs to the mock
whose process id is argv[2] (if given). Returns once they are on the bus. With `--absent`, only
waits until no BlueZ is on the bus.
"""
import json
import os
import sys
import time

import dbus

if sys.argv[1:] == ["--absent"]:
    # Wait until no BlueZ is on the bus (the last test's mock may still be going away).
    bus = dbus.SystemBus()
    for _ in range(200):
        if not bus.name_has_owner("org.bluez"):
            sys.exit(0)
        time.sleep(0.05)
    sys.exit("fake_bluez: org.bluez is still on the bus")

params = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
# With a process id: wait until org.bluez belongs to that process (a mock that is going away
# may still hold the name).
want_pid = int(sys.argv[2]) if len(sys.argv) > 2 else None
bus = dbus.SystemBus()
daemon = dbus.Interface(bus.get_object("org.freedesktop.DBus", "/org/freedesktop/DBus"),
                        "org.freedesktop.DBus")


def ours():
    if not bus.name_has_owner("org.bluez"):
        return False
    if want_pid is None:
        return True
    try:
        owner = daemon.GetNameOwner("org.bluez")
        return int(daemon.GetConnectionUnixProcessID(owner)) == want_pid
    except dbus.exceptions.DBusException:
        return False


for _ in range(200):
    if ours():
        break
    time.sleep(0.05)
else:
    sys.exit("fake_bluez: org.bluez never appeared on the bus")

template = os.path.join(os.path.dirname(os.path.abspath(__file__)), "wt9011_gatt.py")
root = bus.get_object("org.bluez", "/")
root.AddTemplate(template, dbus.Dictionary(params, signature="sv"),
                 dbus_interface="org.freedesktop.DBus.Mock")
print("ready", flush=True)
