"""The set-up tool and start-up checks against the emulator (real pty, real bytes)."""

import io
import os

from servo_emu_helpers import make_emulator

from servo_driver.checks import check_latency, latency_timer_ms
from servo_driver.cli import main
from servo_driver.emulator import Emulator


def run(*argv):
    out = io.StringIO()
    rc = main(list(argv), out=out)
    return rc, out.getvalue()


def test_scan_read_set_id_on_feetech():
    emu = make_emulator("sts")
    try:
        base = ("--port", emu.path, "--model", "STS3215")
        rc, text = run(*base, "scan", "--ids", "0-8")
        assert rc == 0 and "4 servo(s) answered" in text
        rc, text = run(*base, "read", "2", "model_number")
        assert rc == 0 and ": 777" in text
        rc, text = run(*base, "set-id", "4", "9")
        assert rc == 0 and emu.servo(9).get("lock") == 1  # relocked after the EEPROM write
        rc, text = run(*base, "set-id", "1", "2")
        assert rc == 1 and "taken" in text
        rc, text = run(*base, "ping", "9")
        assert rc == 0 and "ok" in text
        rc, text = run(*base, "ping", "4")
        assert rc == 1
    finally:
        emu.stop()


def test_dynamixel_set_baud_and_return_delay_warning():
    emu = Emulator(ids=(1, 2), model="XM430-W350", baud=1_000_000).start()  # factory RDT 250
    try:
        base = ("--port", emu.path, "--model", "XM430-W350")
        rc, text = run(*base, "scan", "--ids", "1-3")
        assert "XM430-W350" in text and "2 servo(s)" in text
        rc, text = run(*base, "check", "--ids", "1-2")
        assert rc == 1 and "Return Delay Time 250" in text and "return_delay_time 0" in text
        rc, _ = run(*base, "write", "1", "return_delay_time", "0")
        rc2, _ = run(*base, "write", "2", "return_delay_time", "0")
        assert rc == rc2 == 0
        rc, text = run(*base, "check", "--ids", "1-2")
        assert rc == 0, text
        rc, text = run(*base, "set-baud", "2", "500000")
        assert rc == 1 and "no baud code" in text  # X-series has no 500 k
        rc, text = run(*base, "set-baud", "2", "2000000")
        assert rc == 0
        assert run(*base, "ping", "2")[0] == 1  # now deaf at 1 Mbps
        emu.set_baud(2_000_000)
        assert run("--port", emu.path, "--baud", "2000000", "--model", "XM430-W350",
                   "ping", "2")[0] == 0
    finally:
        emu.stop()


def test_missing_port_is_a_clear_error(tmp_path):
    rc, text = run("--port", str(tmp_path / "nope"), "ping", "1")
    assert rc == 2 and "cannot open" in text


def test_latency_timer_from_sysfs(tmp_path):
    sysfs = tmp_path / "usb-serial"
    (sysfs / "ttyUSB7").mkdir(parents=True)
    (sysfs / "ttyUSB7" / "latency_timer").write_text("16\n")
    dev = tmp_path / "ttyUSB7"
    dev.touch()
    link = tmp_path / "chat-pm-servo"
    os.symlink(dev, link)  # like the udev name: the check follows it to ttyUSB7
    assert latency_timer_ms(str(link), str(sysfs)) == 16
    [finding] = check_latency(str(link), str(sysfs))
    assert "16 ms" in finding.what and "latency_timer" in finding.fix and "rules" in finding.fix
    (sysfs / "ttyUSB7" / "latency_timer").write_text("1\n")
    assert check_latency(str(link), str(sysfs)) == []
    assert latency_timer_ms("/dev/pts/0", str(sysfs)) is None  # a pty has none
