"""export: the MCAP file read back with the mcap reader has the channels, Foxglove's schema names and one message
per row (poses and signals) or per event; the poses are the run's."""
from __future__ import annotations

import json
import math

from mcap.reader import make_reader

from twin.runs.export import export_mcap
from twin.runs.folder import RunFolder


def test_the_mcap_file_reads_back(twin_run, tmp_path):
    f = tmp_path / "run.mcap"
    counts = export_mcap(twin_run, f, prefix="real")
    run = RunFolder(twin_run)
    rows = len(run.signals["t"])
    with open(f, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        chans = {c.topic: (summary.schemas[c.schema_id].name, c.message_encoding) for c in summary.channels.values()}
        stats = {summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()}
        first = {}
        for schema, channel, message in reader.iter_messages(topics=["/real/object/pose", "/real/signals"]):
            first.setdefault(channel.topic, json.loads(message.data))
    assert chans == {"/real/tf": ("foxglove.FrameTransform", "json"),
                     "/real/object/pose": ("foxglove.PoseInFrame", "json"),
                     "/real/object_est/pose": ("foxglove.PoseInFrame", "json"),
                     "/real/tcp/pose": ("foxglove.PoseInFrame", "json"),
                     "/real/apex/path": ("foxglove.PosesInFrame", "json"),
                     "/real/signals": ("rockwalk.Signals", "json"), "/real/events": ("foxglove.Log", "json")}
    assert stats == counts
    assert stats["/real/signals"] == rows and stats["/real/object/pose"] == rows and stats["/real/tcp/pose"] == rows
    assert stats["/real/tf"] == 3 * rows and stats["/real/events"] == len(run.events)
    assert stats["/real/apex/path"] == len(run.events_of("zero_velocity"))
    sig = first["/real/signals"]
    assert sig["t"] == run.signals["t"][0]
    assert math.isclose(sig["est_phi_deg"], math.degrees(run.signals["est_phi"][0]), rel_tol=1e-12)
    q = first["/real/object/pose"]["pose"]["orientation"]
    assert math.isclose(sum(v * v for v in q.values()), 1.0, rel_tol=1e-9)
