"""upload/setpoints.py: both nodes' setpoint bytes, packed once, are the DBC's."""

from __future__ import annotations

import numpy as np

from cocontour.link import proto
from cocontour.upload.setpoints import build_setpoints


def test_setpoint_frames_are_the_dbcs_bytes():
    rng = np.random.default_rng(7)
    raws = rng.integers(proto.RAW_MIN, proto.RAW_MAX + 1, size=(600, 4))
    raws[:4] = [[proto.RAW_MIN, proto.RAW_MAX, 0, -1]] * 4
    codec = proto.codec()
    for nodes in ((1, 2), (5, 126)):
        sps = build_setpoints(codec, raws, nodes)
        assert len(sps) == 600
        for k in range(600):
            c = proto.sync_counter(k)
            assert sps[k] == (codec.encode(proto.Setpoint(nodes[0], *raws[k, :2].tolist(), c))[1],
                              codec.encode(proto.Setpoint(nodes[1], *raws[k, 2:].tolist(), c))[1])
    assert sps.data.nbytes == 16 * 600
