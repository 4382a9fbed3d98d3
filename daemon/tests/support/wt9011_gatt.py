"""A WT9011DCL-BT50 inside a python3-dbusmock `bluez5` mock: an adapter, the sensor as a BlueZ
device, and its GATT objects (service 0xFFE5, notify 0xFFE4, write 0xFFE9, on the 9a34fb base
some units use). Loaded into the running mock by fake_bluez.py with the mock's AddTemplate, so
this code runs in the mock's process and main loop.

The sensor, like a real one:
- samples from power-on at its rate code's rate times `true_rate_ratio` (starts at 10 Hz,
  bandwidth 20 Hz), `time_scale` times faster in wall time, and keeps sampling while no central
  listens (those frames are lost: the counter in the yaw field jumps);
- takes `FF AA` writes to rate (0x03) and bandwidth (0x1F) only after the unlock command, and
  answers register reads (0x27) with a `55 71` notification;
- while connected and subscribed, notifies its frames every `period_ms`, 1, 2, 3, 4, 1, ...
  frames per notification;
- after `frames` frames notified in all it drops the link for good (Connected = False);
- after `drop_after` frames (0: never) it loses the link for `down_ms` (wall), in one of three
  ways (`drop_mode`): `disconnect` (Connected = False, connections refused while down),
  `remove` (the device object and its GATT objects vanish from BlueZ, then come back),
  `silent` (connected, but nothing notified while down).

Parameters (all optional): adapter, powered, gatt (booleans), name, address, frames, rate_ratio,
time_scale, period_ms, drop_after, drop_mode, down_ms, ignore_bandwidth, refuse_connect,
hang_connect_s (Connect answers only after that long), log_path (JSON lines: what happened, for the test to check).

Every mocked interface has at least one method (bluez-async rejects dbusmock's introspection
XML otherwise: "duplicate field `interface`").
"""
import json
import math
import struct
import time

import dbus
from dbusmock import OBJECT_MANAGER_IFACE, mockobject
from gi.repository import GLib

DEVICE_IFACE = "org.bluez.Device1"
ADAPTER_IFACE = "org.bluez.Adapter1"
SERVICE_IFACE = "org.bluez.GattService1"
CHAR_IFACE = "org.bluez.GattCharacteristic1"
BASE = "-0000-1000-8000-00805f9a34fb"

RATE_HZ = {0x06: 10.0, 0x08: 50.0, 0x09: 100.0, 0x0A: 100.0, 0x0B: 200.0}
REG_RATE, REG_BANDWIDTH, REG_READ, REG_UNLOCK = 0x03, 0x1F, 0x27, 0x69


def failed(msg):
    return dbus.exceptions.DBusException(msg, name="org.bluez.Error.Failed")


def changed(obj, iface, props):
    for k, v in props.items():
        obj.props[iface][k] = v
    obj.EmitSignal(dbus.PROPERTIES_IFACE, "PropertiesChanged", "sa{sv}as",
                   [iface, {k: v for k, v in props.items()}, []])


class Sensor:
    def __init__(self, mock, p):
        self.mock = mock
        self.name = str(p.get("name", "WT901BLE67"))
        self.address = str(p.get("address", "F0:0D:CA:FE:00:67"))
        self.gatt = bool(p.get("gatt", True))
        self.total = int(p.get("frames", 2000))
        self.ratio = float(p.get("rate_ratio", 0.993))
        self.scale = float(p.get("time_scale", 1.0))
        self.period_ms = int(p.get("period_ms", 10))
        self.drop_after = int(p.get("drop_after", 0))
        self.drop_mode = str(p.get("drop_mode", "disconnect"))
        self.down_s = int(p.get("down_ms", 1000)) / 1000.0
        self.ignore_bandwidth = bool(p.get("ignore_bandwidth", False))
        self.refuse_connect = bool(p.get("refuse_connect", False))
        self.hang_connect_s = float(p.get("hang_connect_s", 0.0))
        self.log_path = str(p.get("log_path", ""))
        self.regs = {REG_RATE: 0x06, REG_BANDWIDTH: 0x04, 0x40: 2350, 0x64: 395,
                     0x2E: 0x1234, 0x2F: 7}
        self.unlocked = False
        self.cmd_buf = b""
        # Sampling: index k of the next frame; anchored at (wall time, index) at each rate change.
        self.k = 0
        self.anchor = (time.monotonic(), 0)
        self.sent = 0
        self.burst = 0
        self.connected = False
        self.notifying = False
        self.down_until = 0.0
        self.dropped = False
        self.finished = False
        self.dev_path = None
        self.add_device()
        GLib.timeout_add(self.period_ms, self.tick)

    # ---- log -------------------------------------------------------------------------------
    def log(self, event, **fields):
        if not self.log_path:
            return
        fields["event"] = event
        fields["t"] = time.monotonic()
        with open(self.log_path, "a", encoding="utf-8") as f:
            f.write(json.dumps(fields) + "\n")

    # ---- BlueZ objects ---------------------------------------------------------------------
    def add_device(self):
        path = self.mock.AddDevice("hci0", self.address, self.name)
        self.dev_path = path
        dev = mockobject.objects[path]
        dev.AddMethods(DEVICE_IFACE, [
            ("Connect", "", "", lambda _dev: self.on_connect()),
            ("Disconnect", "", "", lambda _dev: self.on_disconnect()),
        ])
        if not self.gatt:
            return
        svc = path + "/service000c"
        self.notify_path = svc + "/char000d"
        self.write_path = svc + "/char0010"
        self.mock.AddObject(svc, SERVICE_IFACE, {
            "UUID": dbus.String("0000ffe5" + BASE),
            "Primary": dbus.Boolean(True),
            "Device": dbus.ObjectPath(path),
            "Includes": dbus.Array([], signature="o"),
        }, [("Dummy", "", "", "")])
        self.mock.AddObject(self.notify_path, CHAR_IFACE, {
            "UUID": dbus.String("0000ffe4" + BASE),
            "Service": dbus.ObjectPath(svc),
            "Value": dbus.Array([], signature="y"),
            "Notifying": dbus.Boolean(False),
            "Flags": dbus.Array(["notify"], signature="s"),
        }, [
            ("StartNotify", "", "", lambda _c: self.on_start_notify()),
            ("StopNotify", "", "", lambda _c: self.on_stop_notify()),
            ("ReadValue", "a{sv}", "ay", lambda _c, _o: dbus.Array([], signature="y")),
        ])
        self.mock.AddObject(self.write_path, CHAR_IFACE, {
            "UUID": dbus.String("0000ffe9" + BASE),
            "Service": dbus.ObjectPath(svc),
            "Value": dbus.Array([], signature="y"),
            "Notifying": dbus.Boolean(False),
            "Flags": dbus.Array(["write-without-response", "write"], signature="s"),
        }, [
            ("WriteValue", "aya{sv}", "", lambda _c, value, _o: self.on_write(bytes(value))),
            ("ReadValue", "a{sv}", "ay", lambda _c, _o: dbus.Array([], signature="y")),
        ])

    def remove_device(self):
        root = mockobject.objects["/"]
        for path in sorted([p for p in mockobject.objects if p.startswith(self.dev_path)],
                           reverse=True):
            ifaces = list(mockobject.objects[path].props.keys())
            self.mock.RemoveObject(path)
            root.EmitSignal(OBJECT_MANAGER_IFACE, "InterfacesRemoved", "oas",
                            [dbus.ObjectPath(path), ifaces])
        self.dev_path = None

    def dev(self):
        return mockobject.objects.get(self.dev_path) if self.dev_path else None

    # ---- link ------------------------------------------------------------------------------
    def on_connect(self):
        if self.hang_connect_s > 0:
            # A bluetoothd that does not answer: the whole mock stalls, as a hung daemon would.
            time.sleep(self.hang_connect_s)
        now = time.monotonic()
        if self.refuse_connect or self.finished or now < self.down_until:
            self.log("connect refused")
            raise failed("le-connection-abort-by-local")
        if not self.connected:
            self.connected = True
            changed(self.dev(), DEVICE_IFACE, {
                "Connected": dbus.Boolean(True, variant_level=1),
                "ServicesResolved": dbus.Boolean(True, variant_level=1),
            })
        self.log("connected", k=self.k)

    def on_disconnect(self):
        if not self.connected:
            raise dbus.exceptions.DBusException("Not Connected",
                                                name="org.bluez.Error.NotConnected")
        self.link_down()
        self.log("disconnected by the central")

    def link_down(self):
        self.connected = False
        self.notifying = False
        self.unlocked = False
        dev = self.dev()
        if dev is not None:
            changed(dev, DEVICE_IFACE, {
                "Connected": dbus.Boolean(False, variant_level=1),
                "ServicesResolved": dbus.Boolean(False, variant_level=1),
            })

    def on_start_notify(self):
        if not self.connected:
            raise failed("Not connected")
        self.notifying = True
        mockobject.objects[self.notify_path].props[CHAR_IFACE]["Notifying"] = dbus.Boolean(True)
        self.log("subscribed", k=self.k)

    def on_stop_notify(self):
        self.notifying = False

    def notify(self, data):
        n = mockobject.objects[self.notify_path]
        n.EmitSignal(dbus.PROPERTIES_IFACE, "PropertiesChanged", "sa{sv}as", [
            CHAR_IFACE, {"Value": dbus.Array(data, signature="y", variant_level=1)}, []])

    # ---- commands --------------------------------------------------------------------------
    def on_write(self, data):
        if not self.connected:
            raise failed("Not connected")
        self.cmd_buf += data
        while True:
            p = self.cmd_buf.find(b"\xff\xaa")
            if p < 0 or len(self.cmd_buf) < p + 5:
                break
            reg, lo, hi = self.cmd_buf[p + 2], self.cmd_buf[p + 3], self.cmd_buf[p + 4]
            self.cmd_buf = self.cmd_buf[p + 5:]
            self.log("command", reg=reg, lo=lo, hi=hi)
            if reg == REG_UNLOCK and (lo, hi) == (0x88, 0xB5):
                self.unlocked = True
            elif reg == REG_RATE and self.unlocked:
                due = self.due()
                self.regs[REG_RATE] = lo
                self.anchor = (time.monotonic(), due)
            elif reg == REG_BANDWIDTH and self.unlocked and not self.ignore_bandwidth:
                self.regs[REG_BANDWIDTH] = lo
            elif reg == REG_READ and self.notifying:
                vals = [self.regs.get(lo + i, 0) for i in range(4)]
                self.notify(bytes([0x55, 0x71, lo, 0]) + struct.pack("<4h", *vals) + bytes(8))

    # ---- sampling --------------------------------------------------------------------------
    def rate(self):
        return RATE_HZ.get(self.regs[REG_RATE], 10.0) * self.ratio

    def due(self):
        t0, k0 = self.anchor
        return k0 + int(math.floor((time.monotonic() - t0) * self.scale * self.rate()))

    def advance(self):
        """Frames sampled while nobody listens are lost."""
        due = self.due()
        if due > self.k:
            self.k = due

    def frame(self, k):
        t = k / self.rate()
        z = 1.0 + 0.82 * math.sin(2 * math.pi * 29.17 * t)
        raw = max(-32768, min(32767, int(round(z / 16.0 * 32768))))
        return bytes([0x55, 0x61]) + struct.pack("<9h", 0, 0, raw, 0, 0, 0, 0, 0, k & 0x7FFF)

    def tick(self):
        now = time.monotonic()
        if self.dropped and now >= self.down_until:
            self.dropped = False
            self.log("restored", k=self.due())
            if self.drop_mode == "remove":
                self.add_device()
        if self.finished or self.dropped or not (self.connected and self.notifying):
            self.advance()
            return True
        due = self.due()
        while self.k < due:
            count = 1 + self.burst % 4
            self.burst += 1
            data = b""
            for _ in range(count):
                if self.k >= due:
                    break
                data += self.frame(self.k)
                self.k += 1
                self.sent += 1
                if self.sent == self.drop_after or self.sent >= self.total:
                    break
            self.notify(data)
            if self.sent >= self.total:
                self.finished = True
                self.log("finished", k=self.k, sent=self.sent)
                self.link_down()
                return True
            if self.sent == self.drop_after:
                self.drop()
                return True
        return True

    def drop(self):
        self.dropped = True
        self.down_until = time.monotonic() + self.down_s
        self.log("dropped", mode=self.drop_mode, k=self.k, sent=self.sent)
        if self.drop_mode == "disconnect":
            self.link_down()
        elif self.drop_mode == "remove":
            self.connected = False
            self.notifying = False
            self.unlocked = False
            self.remove_device()


def load(mock, parameters):
    p = {str(k): v for k, v in (parameters or {}).items()}
    if not bool(p.get("adapter", True)):
        return
    mock.AddAdapter("hci0", "rig-test")
    if not bool(p.get("powered", True)):
        adapter = mockobject.objects["/org/bluez/hci0"]
        changed(adapter, ADAPTER_IFACE, {"Powered": dbus.Boolean(False, variant_level=1)})
    if bool(p.get("device", True)):
        mock.sensor = Sensor(mock, p)
