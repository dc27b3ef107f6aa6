"""link/ifstats.py: the interface's rx_dropped counter, read from a sysfs-shaped tree."""

from cocontour.link import ifstats


def test_rx_dropped_is_read_from_the_interfaces_statistics(tmp_path):
    stats = tmp_path / "vcan0" / "statistics"
    stats.mkdir(parents=True)
    (stats / "rx_dropped").write_text("1120\n")
    assert ifstats.rx_dropped("vcan0", root=tmp_path) == 1120


def test_no_interface_or_an_unreadable_counter_is_none(tmp_path):
    assert ifstats.rx_dropped("vcan9", root=tmp_path) is None
    stats = tmp_path / "can0" / "statistics"
    stats.mkdir(parents=True)
    (stats / "rx_dropped").write_text("n/a\n")
    assert ifstats.rx_dropped("can0", root=tmp_path) is None
