"""Rewrite the intact part of a log (a killed run's, say) as a complete, indexed MCAP,
with the run's summary of what it holds (rigd.recording.digest) that the cut
file lacked."""

from __future__ import annotations

from pathlib import Path

from mcap.writer import CompressionType, Writer

from rigd import __version__
from rigd.recording.digest import SUMMARY, RunDigest
from rigd.replay.mcapscan import McapScan, ScanReport


def salvage(src: Path, dst: Path, metadata: dict[str, dict[str, str]] | None = None) -> ScanReport:
    """Copy every message of every intact chunk of ``src`` into ``dst``, with its
    schemas, channels and metadata (``metadata`` replaces entries by name)."""
    first = McapScan(src, topics=())
    for _ in first:  # a pass for the metadata, which readers want before the messages
        pass
    meta = dict(first.report.metadata)
    meta.update(metadata or {})
    meta.pop(SUMMARY, None)  # an earlier part's, or a stale one: this file's is made below
    digest = RunDigest(meta)
    scan = McapScan(src)
    with dst.open("wb") as fh:
        writer = Writer(
            fh, chunk_size=1024 * 1024, compression=CompressionType.ZSTD, enable_data_crcs=True
        )
        writer.start(profile="", library=f"rigd {__version__} salvage")
        for name, values in meta.items():
            writer.add_metadata(name, values)
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        by_topic: dict[str, int] = {}
        seq: dict[int, int] = {}
        for topic, log_time, data in scan:
            cid = by_topic.get(topic)
            if cid is None:
                cid = _register(writer, scan.report, topic, schema_ids, channel_ids)
                by_topic[topic] = cid
            n = seq.get(cid, 0)
            seq[cid] = n + 1
            writer.add_message(cid, log_time, data, log_time, sequence=n)
            digest.add(topic, data)
        writer.add_metadata(SUMMARY, digest.record([dst.name]))
        writer.finish()
    return scan.report


def _register(
    writer: Writer,
    rep: ScanReport,
    topic: str,
    schema_ids: dict[int, int],
    channel_ids: dict[int, int],
) -> int:
    old = next(k for k, v in rep.topics.items() if v == topic)
    sid_old, _, encoding = rep.channels[old]
    sid = 0
    if sid_old:
        if sid_old not in schema_ids:
            name, schema_encoding, data = rep.schemas[sid_old]
            schema_ids[sid_old] = writer.register_schema(name, schema_encoding, data)
        sid = schema_ids[sid_old]
    channel_ids[old] = writer.register_channel(topic, encoding, sid)
    return channel_ids[old]
