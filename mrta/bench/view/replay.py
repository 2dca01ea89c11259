"""The viewer alone on a recording (`mrta bench view --replay FILE`): the recording's chunks streamed to the viewer
at the pace they were logged (each when the run time of its last row comes), with fresh wall-clock stamps each
second (viz.CLOCK), and no team on the host's cores. The same recording replayed twice in the same conditions is
an A/B of what the team sends, free of the team's own load.

    python -m mrta.bench.view.replay FILE URL OUT.rrd SCENARIO [SECONDS [TICK]]

(the bench's child, in the team's place): streams to the viewer at URL and writes its own stamps (with the
replayed chunks) to OUT.rrd, where the bench reads them as it reads a team's.
"""

from __future__ import annotations

import math
import sys
import time
import warnings


def chunk_time(batch, timeline: str) -> float:
    """The run time (s) of a chunk's last row on `timeline`; -inf for a chunk without it (sent first)."""
    if timeline not in batch.schema.names:
        return -math.inf
    times = [t for t in batch.column(timeline).cast("int64").to_pylist() if t is not None]
    return max(times) / 1e9 if times else -math.inf


def schedule(chunks, timeline: str, skip: str) -> list:
    """[(run time, chunk)] in sending order: static chunks first, then by the run time of their last row; the
    recording's own stamps (entity `skip`) left out (the replay stamps afresh)."""
    out = []
    for chunk in chunks:
        if chunk.entity_path.lstrip("/") == skip:
            continue
        at = -math.inf if chunk.is_static else chunk_time(chunk.to_record_batch(), timeline)
        out.append((at, chunk))
    out.sort(key=lambda pair: pair[0])
    return out


def rebatch(plan: list, tick: float) -> list:
    """The rows of one entity within one `tick` of run time merged into one chunk, as the SDK's batcher merges what a
    real-time process logs within its flush tick (a lock-step recording, logged slowly, has a chunk per row)."""
    import pyarrow as pa
    from rerun.chunk import Chunk

    groups: dict = {}
    out = []
    for at, chunk in plan:
        if not math.isfinite(at):
            out.append((at, chunk))
            continue
        batch = chunk.to_record_batch()
        groups.setdefault((chunk.entity_path, tuple(batch.schema.names), math.floor(at / tick)), []).append((at, batch))
    for parts in groups.values():
        batches = [b for _, b in parts]
        meta = {k: v for k, v in (batches[0].schema.metadata or {}).items() if k != b"rerun:id"}  # a new chunk id
        try:
            table = pa.Table.from_batches(batches).combine_chunks().replace_schema_metadata(meta)
        except pa.ArrowInvalid:  # the same entity's rows with other types: kept apart
            out += [(at, c) for at, b in parts for c in Chunk.from_record_batch(b)]
            continue
        out += [(max(at for at, _ in parts), c) for b in table.to_batches() for c in Chunk.from_record_batch(b)]
    out.sort(key=lambda pair: pair[0])
    return out


def replay(path: str, url: str, out: str, scenario_name: str, seconds: float = math.inf, tick: float = 0.0) -> int:
    """Send the chunks of `path` to the viewer at `url` in real time, stamping each second; returns the chunks sent."""
    import rerun as rr
    from rerun.chunk import RrdReader

    from mrta.config import load_scenario
    from mrta.run.viz import APP_ID, CLOCK, LIVE_WINDOW, TIMELINE_TIME, blueprint
    from mrta.run.viz_sinks import _grpc_url

    with warnings.catch_warnings():  # a recorder's .rrd has no footer: rerun says so, and reads it whole
        warnings.simplefilter("ignore")
        plan = schedule(RrdReader(path).stream().to_chunks(), TIMELINE_TIME, CLOCK)
    plan = [(at, c) for at, c in plan if at <= seconds]
    if tick > 0:
        plan = rebatch(plan, tick)
    rec = rr.RecordingStream(APP_ID, batcher_config=rr.ChunkBatcherConfig.LOW_LATENCY())
    rec.set_sinks(rr.GrpcSink(_grpc_url(url)), rr.FileSink(out))
    rec.send_blueprint(blueprint(load_scenario(scenario_name), LIVE_WINDOW))
    t0, next_stamp, sent = time.time(), 0.0, 0
    for at, chunk in plan:
        while at > 0 and (now := time.time() - t0) < at:
            if now >= next_stamp:  # the stamp: the wall clock at run time `now`, as the team's LiveView logs it
                rec.set_time(TIMELINE_TIME, duration=now)
                rec.log(CLOCK, rr.Scalars(time.time()))
                next_stamp = math.floor(now) + 1.0
            time.sleep(min(0.01, max(0.0, at - now)))
        rec.send_chunks(chunk)
        sent += 1
    rec.flush(timeout_sec=5.0)
    rec.disconnect()
    return sent


if __name__ == "__main__":
    args = sys.argv[1:]
    seconds, tick = (float(a) for a in (args[4:6] + ["inf", "0"])[:2])
    n = replay(args[0], args[1], args[2], args[3], seconds, tick)
    print(f"replayed {n} chunks", file=sys.stderr)
