"""link/bus.py: opening a channel that is not there or is down, the candump log, and
CanBus as the port type (link/port.py) that cia402 and upload take."""

from __future__ import annotations

import errno
import subprocess
import sys
from pathlib import Path

import pytest

from cocontour.core.errors import BusError, InputError
from cocontour.link import bus as busmod
from cocontour.link import port, proto
from fakes import FakeNodes

CREATE = "sudo modprobe vcan; sudo ip link add dev {ch} type vcan; sudo ip link set up {ch}"


def test_missing_channel_gives_the_commands_that_create_it():
    # This machine's kernel has no CAN (errno 97); elsewhere the interface is absent (19).
    ch = "cctest-none0"
    with pytest.raises(BusError) as info:
        busmod.CanBus(ch)
    msg = str(info.value)
    assert f"cannot open CAN channel {ch}" in msg
    assert CREATE.format(ch=ch) in msg
    assert "tools/vcan-run --" in msg
    assert isinstance(info.value.__cause__, OSError)
    assert info.value.__cause__.errno in (errno.EAFNOSUPPORT, errno.ENODEV)


def test_vcan0_on_a_kernel_without_can():
    try:
        b = busmod.CanBus("vcan0")
    except BusError as err:
        if err.__cause__.errno != errno.EAFNOSUPPORT:
            pytest.skip("this kernel has CAN; vcan0 is just absent")
        assert "this kernel has no SocketCAN" in str(err)
        assert "Address family not supported" in str(err)
        assert CREATE.format(ch="vcan0") in str(err)
    else:
        b.close()
        pytest.skip("vcan0 exists here")


@pytest.mark.parametrize("code,words,fix", [
    (errno.EAFNOSUPPORT, "this kernel has no SocketCAN", CREATE.format(ch="vcan7")),
    (errno.ENODEV, "no such network interface", CREATE.format(ch="vcan7")),
    (errno.EPROTONOSUPPORT, "lacks CAN raw/BCM sockets", "sudo modprobe -a can-raw can-bcm"),
    (errno.EPERM, "ip link show vcan7", CREATE.format(ch="vcan7")),
])
def test_open_error_messages(code, words, fix):
    err = busmod.open_error("vcan7", OSError(code, "boom"))
    assert isinstance(err, BusError)
    assert words in str(err) and fix in str(err)


def test_log_path_in_a_missing_folder_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot write the CAN log"):
        busmod.CandumpLog(tmp_path / "no" / "run.log", "vcan0")


def test_candump_log_is_what_cantools_decode_reads(tmp_path):
    path = tmp_path / "run.log"
    log = busmod.CandumpLog(path, "vcan0")
    sent = [proto.Sync(1), proto.Setpoint(1, 246913, -246913, 1), proto.Setpoint(2, 0, 0, 1)]
    got = [proto.Feedback(1, 246913, -246913, 1, 0), proto.Feedback(2, 0, 0, 1, 5),
           proto.Status(2, 5, 1, 2, 3, 0x8130), proto.Heartbeat(1, 5)]
    t = 1700000000.0
    for i, f in enumerate(sent + got):
        log.write_frame(t + i * 1e-3, *proto.encode(f), transmitted=f in sent)
    log.close()
    lines = path.read_text().splitlines()
    assert lines[0] == "(1700000000.000000) vcan0 080#01 T"
    assert lines[3].startswith("(1700000000.003000) vcan0 181#81C4037F3BFC01 R")
    with path.open() as f:
        out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line",
                              str(proto.DBC_PATH)], stdin=f, capture_output=True, text=True,
                             check=True).stdout.splitlines()
    assert len(out) == len(lines)
    assert "SYNC(Counter: 1)" in out[0]
    assert "SETPOINT_1(Joint1TargetPosition: 0.1234565 rad, Joint2TargetPosition: -0.1234565 rad" in out[1]
    assert "FEEDBACK_2(" in out[4] and "Missed: 1, Rejected: 0, Limit: 1, Fault: 0" in out[4]
    assert "STATUS_2(NmtState: OPERATIONAL" in out[5]
    assert "HEARTBEAT_1(NmtState: OPERATIONAL)" in out[6]
    # and proto's reader gives back every frame as written, in order
    assert proto.read_candump_log(path) == [
        (pytest.approx(t + i * 1e-3, abs=1e-6), *proto.encode(f)) for i, f in enumerate(sent + got)]


def fake_sysfs(tmp_path, name, kind, flags):
    d = tmp_path / name
    d.mkdir()
    (d / "type").write_text(f"{kind}\n")
    (d / "flags").write_text(f"0x{flags:x}\n")
    return tmp_path


def test_a_down_interface_is_refused_with_the_command_that_brings_it_up(tmp_path):
    sysfs = fake_sysfs(tmp_path, "vcan1", 280, 0x80)     # NOARP, not UP
    with pytest.raises(BusError, match=r"CAN channel vcan1 exists but is down.*sudo ip link set up vcan1"):
        busmod.check_interface("vcan1", sysfs)


def test_an_up_can_interface_passes_and_a_missing_one_is_left_to_the_socket(tmp_path):
    sysfs = fake_sysfs(tmp_path, "vcan0", 280, 0xC1)
    busmod.check_interface("vcan0", sysfs)
    busmod.check_interface("vcan9", sysfs)


def test_a_non_can_interface_is_refused(tmp_path):
    sysfs = fake_sysfs(tmp_path, "eth0", 1, 0x1003)
    with pytest.raises(BusError, match="eth0: it is a network interface but not a CAN one"):
        busmod.check_interface("eth0", sysfs)


# --- link/port.py: the port type the logic talks through ---------------------------------------

def test_can_bus_and_the_fake_are_the_port_type():
    # mypy checks CanBus against port.HostBus structurally where upload.run opens the bus;
    # here at run time: the methods are there, on the real bus and on the tests' stand-in
    assert issubclass(busmod.CanBus, port.HostBus) and issubclass(busmod.CanBus, port.BusLike)
    assert isinstance(FakeNodes(), port.HostBus)


def test_binding_to_a_network_interface_that_is_not_can_says_so():
    # binding a CAN socket to a non-CAN interface fails with ENODEV, as for a missing one:
    # the loopback interface (type 772) is named as not CAN, not as missing
    assert Path("/sys/class/net/lo/type").read_text().strip() == "772"
    with pytest.raises(BusError, match="cannot use lo: it is a network interface but not a CAN one"):
        raise busmod.open_error("lo", OSError(errno.ENODEV, "No such device"))
    assert "no such network interface" in str(busmod.open_error("cctest-none0", OSError(errno.ENODEV, "x")))
