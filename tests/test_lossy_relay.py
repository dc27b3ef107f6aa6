"""tools/lossy-relay: which frames it drops."""

from __future__ import annotations

from pathlib import Path

from cocontour.link import proto
from cocontour.upload.setpoints import build_setpoints
from fakes import plan_raws


def load_relay():
    import importlib.machinery
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "tools" / "lossy-relay"
    loader = importlib.machinery.SourceFileLoader("lossy_relay", str(path))
    spec = importlib.util.spec_from_loader("lossy_relay", loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


def test_relay_drops_a_seeded_fraction_of_setpoints_and_records_their_cycle():
    relay = load_relay()
    codec = proto.codec()
    sps = build_setpoints(codec, plan_raws(5000), (1, 2))

    def run(seed):
        d = relay.Dropper(0.01, seed)
        assert d.host_frame(*proto.encode(proto.Nmt(1, 1))) is None
        for k in range(5000):
            for cob, data in ((0x201, sps[k][0]), (0x202, sps[k][1])):
                rec = d.host_frame(cob, data)
                if rec is not None:
                    assert rec["cycle"] == k and rec["counter"] == proto.sync_counter(k)
                    assert rec["node"] == cob - 0x200 and bytes.fromhex(rec["data"]) == data
            assert d.host_frame(*proto.encode(proto.Sync(proto.sync_counter(k)))) is None
            assert d.host_frame(*proto.encode(proto.HostHeartbeat())) is None
        return d

    a, b, c = run(1), run(1), run(2)
    assert a.dropped == b.dropped != c.dropped
    assert a.setpoints == 10000 and 60 <= len(a.dropped) <= 140
    only = relay.Dropper(1.0, 1, only_node=2)
    assert only.host_frame(0x201, sps[0][0]) is None and only.host_frame(0x202, sps[0][1]) is not None
