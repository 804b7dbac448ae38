"""Recordings to training episodes: synchronize, decode, resize, attach progress targets, write atomically.

One bag becomes one episode (:mod:`.dataset` has the format). The pipeline of :func:`export_bag`:

1. the bag's three image topics are read in log-time (= receive) order, each message as a light
   :class:`~.bag.ImageRecord` whose header stamp is parsed from the raw CDR bytes, pixels untouched;
2. records are fed as (stream, stamp, record) into :class:`~.sync.ApproximateTimeSynchronizer`,
   the class the live sync node uses, so offline ticks are the ticks the robot would have seen; the
   stamp is the header stamp or the log (receipt) time, per stream, chosen by the live nodes' rule
   (:class:`~.stamps.StreamStamps`: ``auto`` takes log time for a stream whose stamps are zero or frozen);
   with ``tick_rate_hz`` the sets are then resampled to that rate as the live node does
   (:class:`~.rates.TickResampler`);
3. only the members of emitted sets are decoded, straight to the export size (a JPEG is decoded at
   1/2, 1/4 or 1/8 scale in the DCT domain when that still covers the target size);
4. progress targets and active-skill indices are computed by :mod:`.annotations` at the tick stamps
   (the newest member of each set);
5. the episode is written to ``<root>/.<episode>.tmp`` and renamed, so a failure or Ctrl-C leaves none.

Bad frames (a truncated message, a refused encoding, a data length that does not match the image, a
JPEG that does not decode) are handled as the live nodes handle them: a message that fails the
structural check skillformer-sync makes on arrival is dropped before synchronization, and a set whose
member does not decode is dropped as skillformer-infer drops it. ``on_bad_frame`` decides what that
means for the episode: ``fail`` (default) exports nothing and names every bad frame of the recording
(topic, message index, reason); ``skip`` keeps the episode and lists every dropped frame and set in
its metadata (``bad_frames``).

The settings are an :class:`~.export_config.ExportConfig`. :func:`export_bags` runs that over many
recordings in a process pool, skips episodes already exported with the same settings (resume), and
rewrites ``index.json`` atomically with a deterministic split.
"""

from __future__ import annotations

import multiprocessing
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, ThreadPoolExecutor, wait
from contextlib import nullcontext
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from .annotations import active_skill_indices, load_annotation, progress_targets, validate_annotation
from ..bag import BagReader, CompressedImageMsg, bag_duration_s, find_bags
from .dataset import (
    EPISODE_FILENAME,
    EpisodeData,
    SplitRule,
    check_episode_id,
    scan_episodes,
    write_episode,
    write_index,
)
from ..errors import BagError, ConfigError, DatasetError, ImageError, SkillformerError, TaskError
from ..images import DEFAULT_PASSTHROUGH, channels_of, compressed_kind
from ..streams import STREAMS
from .export_config import BAD_FRAME_POLICIES, DEFAULT_EXPORT_SYNC, ExportConfig, ExportReport
from ..sync.rates import TickResampler, held_stamps
from ..sync.stamps import StreamStamps, stamp_quality
from ..tasks import TaskSpec, builtin_task, builtin_task_names, resolve_task

__all__ = ["ExportConfig", "ExportReport", "export_bag", "export_bags", "DEFAULT_EXPORT_SYNC", "BAD_FRAME_POLICIES",
           "check_record"]

_NS_PER_S = 1_000_000_000


def _resolve_task(task: TaskSpec | str | None, annotation_task: str, source: str = "") -> TaskSpec:
    """The given task (a TaskSpec, a built-in name or a task YAML path), else the annotation's task, which
    must then be a built-in one (a task of your own is given as its YAML file)."""
    if task is not None:
        return resolve_task(task)
    if annotation_task in builtin_task_names():
        return builtin_task(annotation_task)
    raise TaskError(f"{source}: the annotation names task {annotation_task!r}, which is not a built-in task "
                    f"({', '.join(builtin_task_names())}); give its task YAML file (--task path/to/"
                    f"{annotation_task}.yaml)")


def _spread_summary(stamps: np.ndarray) -> dict[str, float]:
    spread_ms = (stamps.max(axis=1) - stamps.min(axis=1)) / 1e6  # (T,)
    return {
        "mean_ms": float(spread_ms.mean()),
        "p95_ms": float(np.percentile(spread_ms, 95)),
        "max_ms": float(spread_ms.max()),
    }


def _resolve_topics(bag: BagReader, topics: Sequence[str]) -> list[str]:
    """The configured topics, or their image_transport ``<topic>/compressed`` twin when only that was
    recorded (realsense-ros publishes both; a bag often keeps just the compressed one)."""
    recorded = bag.topics
    resolved = []
    for topic in topics:
        if topic not in recorded and f"{topic}/compressed" in recorded:
            topic = f"{topic}/compressed"
        resolved.append(topic)
    return resolved


def check_record(record: Any, passthrough: str = DEFAULT_PASSTHROUGH) -> None:
    """The structural check the live synchronizer makes on arrival, without decoding pixels: the CDR
    parses, the encoding / format is one that is decoded, the size is not zero and the data length fits.
    :class:`BagError` naming the bag, topic and message index otherwise."""
    msg = record.message()
    try:
        if isinstance(msg, CompressedImageMsg):
            compressed_kind(msg.format, record.where)
            if len(msg.data) == 0:
                raise ImageError(f"{record.where}: empty CompressedImage data")
            return
        channels = channels_of(msg.encoding, record.where, passthrough=passthrough)
        if msg.width == 0 or msg.height == 0:
            raise ImageError(f"{record.where}: image has zero size {msg.width}x{msg.height}")
        step = msg.step or msg.width * channels
        if step < msg.width * channels:
            raise ImageError(f"{record.where}: step {step} < width*channels {msg.width * channels}")
        if len(msg.data) != step * msg.height:
            raise ImageError(f"{record.where}: data length {len(msg.data)} != step*height {step * msg.height}")
    except ImageError as exc:
        raise BagError(str(exc)) from None


def _bad_frame_reason(exc: Exception, record: Any) -> str:
    """The error without the ``<bag>: topic T message i:`` prefix (the entry names them already)."""
    text = str(exc)
    marker = f"message {record.index}: "
    return text.split(marker, 1)[1] if marker in text else text


#: Threads that decode the members of emitted sets while the main thread reads and synchronizes the
#: bag (OpenCV's JPEG decoding and resizing release the GIL); at most this many sets wait for theirs.
DECODE_THREADS = 2
_DECODE_AHEAD = 64


def _synchronize(bag: BagReader, config: ExportConfig,
                 decode_threads: int = DECODE_THREADS) -> tuple[list[np.ndarray], np.ndarray, dict[str, Any]]:
    """Frames (rgb, left, right) as (T, H, W, 3) arrays, member stamps (T, 3), sync record.

    Bad frames are dropped as the live nodes drop them and listed in ``record["bad_frames"]`` (each with
    topic, index, stream, reason and ``dropped``: ``message`` before synchronization, or ``set`` when a
    synchronized set is dropped because this member does not decode); the caller applies the policy.
    Members are decoded in ``decode_threads`` threads (1: in this thread), in order: the frames, the
    stamps and the list of bad frames are the same for any number.
    """
    with ThreadPoolExecutor(max_workers=decode_threads) if decode_threads > 1 else nullcontext() as pool:
        return _synchronize_with(bag, config, pool)


def _synchronize_with(bag: BagReader, config: ExportConfig,
                      pool: ThreadPoolExecutor | None) -> tuple[list[np.ndarray], np.ndarray, dict[str, Any]]:
    topics = _resolve_topics(bag, config.topics)
    types = bag.check_image_topics(topics)
    stream_of = {topic: i for i, topic in enumerate(topics)}
    sizes = (config.rgb_size, config.tactile_size, config.tactile_size)
    passthrough = config.passthrough_encodings
    frames: list[list[np.ndarray]] = [[], [], []]
    stamps: list[tuple[int, ...]] = []
    sync = config.sync.make(3)
    choosers = [StreamStamps(name, source) for name, source in zip(STREAMS, config.stamp_sources)]
    headers: list[list[int]] = [[], [], []]
    resampler = None if config.tick_rate_hz is None else TickResampler(config.tick_rate_hz)
    bad: list[dict[str, Any]] = []
    sets_dropped = 0

    # Emitted sets whose members are being decoded: (set, repeat, its decoded members), oldest first.
    pending: deque[tuple[Any, int, Callable[[], list[np.ndarray | Exception]]]] = deque()

    def decode_members(payloads: Sequence[Any]) -> list[np.ndarray | Exception]:
        """Each member's frame at the export size, or the BagError / ImageError it raised."""
        out: list[np.ndarray | Exception] = []
        for i, record in enumerate(payloads):
            try:
                out.append(record.decode(size=sizes[i], passthrough=passthrough[i]))
            except (BagError, ImageError) as exc:
                out.append(exc)
        return out

    def settle(keep: int = 0) -> None:
        """Collect the decoded members of the oldest pending sets until at most ``keep`` wait."""
        nonlocal sets_dropped
        while len(pending) > keep:
            s, repeat, decoded = pending.popleft()
            members = []
            for i, (record, frame) in enumerate(zip(s.payloads, decoded())):
                if isinstance(frame, Exception):  # the set is dropped, as skillformer-infer drops it
                    bad.append({"topic": record.topic, "index": record.index, "stream": STREAMS[i],
                                "reason": _bad_frame_reason(frame, record), "dropped": "set"})
                else:
                    members.append(frame)
            if len(members) != len(s.payloads):
                sets_dropped += 1
                continue
            for k in range(repeat):  # a held set (input slower than tick_rate_hz): the same frames again
                for i, frame in enumerate(members):
                    frames[i].append(frame)
                stamps.append(held_stamps(s.stamps_ns, k))

    def bad_message(topic: str, index: int, reason: str) -> None:
        settle()  # earlier sets' bad members first: the list stays in message order
        bad.append({"topic": topic, "index": index, "stream": STREAMS[stream_of[topic]], "reason": reason,
                    "dropped": "message"})

    def take(sets: list) -> None:
        # Decode only now: the members of emitted sets, straight to the export size.
        for s in sets:
            repeat = 1 if resampler is None else resampler.ticks_for(max(s.stamps_ns))
            if repeat == 0:
                continue
            if pool is None:
                pending.append((s, repeat, lambda payloads=s.payloads: decode_members(payloads)))
            else:
                pending.append((s, repeat, pool.submit(decode_members, s.payloads).result))
        settle(keep=_DECODE_AHEAD if pool is not None else 0)

    first_log_ns = last_log_ns = None
    for record in bag.images(topics, on_bad=bad_message):
        if first_log_ns is None:
            first_log_ns = record.log_time_ns
        last_log_ns = record.log_time_ns
        stream = stream_of[record.topic]
        try:
            check_record(record, passthrough[stream])
        except BagError as exc:  # refused on arrival, as skillformer-sync refuses it
            bad_message(record.topic, record.index, _bad_frame_reason(exc, record))
            continue
        headers[stream].append(record.stamp_ns)
        take(sync.add(stream, choosers[stream].choose(record.stamp_ns, record.log_time_ns), record))
    take(sync.flush())
    settle()
    stats = sync.stats()
    if not stamps:
        if bad and config.on_bad_frame == "fail":
            raise BagError(_bad_frames_error(bag.path, bad))
        why = _why_no_sets(topics, choosers, headers, stats, config, resampler, bad)
        raise DatasetError(f"{bag.path}: no synchronized sets from {topics}: {why}")
    stamp_array = np.asarray(stamps, dtype=np.int64)  # (T, 3)
    arrays = [np.stack(f) for f in frames]  # 3 x (T, H, W, 3)
    record = {
        "config": config.fingerprint()["sync"],
        "topics": dict(zip(STREAMS, topics)),
        "types": {STREAMS[i]: types[t] for t, i in stream_of.items()},
        "stats": stats,
        "stamps": {STREAMS[i]: choosers[i].using for i in range(3)},
        "stamp_faults": {STREAMS[i]: choosers[i].fault.value for i in range(3) if choosers[i].fault is not None},
        **({"resampled": resampler.stats()} if resampler is not None else {}),
        "bad_frames": {"count": len(bad), "messages_dropped": sum(b["dropped"] == "message" for b in bad),
                       "sets_dropped": sets_dropped, "frames": bad},
        "spread": _spread_summary(stamp_array),
        "recording_s": ((last_log_ns - first_log_ns) / _NS_PER_S) if first_log_ns is not None else 0.0,
    }
    return arrays, stamp_array, record


def _bad_frames_error(bag: Path | str, bad: Sequence[dict[str, Any]]) -> str:
    """Every bad frame of a recording, for the ``fail`` policy's error."""
    listed = "; ".join(f"{b['topic']} message {b['index']}: {b['reason']}" for b in bad)
    return (f"{bag}: {len(bad)} bad frame(s), so the episode is not exported (--on-bad-frame skip drops them as "
            f"the live nodes do and records them in the episode): {listed}")


def _why_no_sets(topics: Sequence[str], choosers: Sequence[StreamStamps], headers: Sequence[Sequence[int]],
                 stats: dict[str, Any], config: ExportConfig, resampler: TickResampler | None,
                 bad: Sequence[dict[str, Any]] = ()) -> str:
    """Why a recording formed no set, naming the stream: zero / frozen stamps before any slop question."""
    reasons = []
    for i, topic in enumerate(topics):
        quality = stamp_quality(headers[i])
        rejected = [b for b in bad if b["topic"] == topic]
        if not headers[i] and rejected:
            reasons.append(f"every message of {topic} is bad ({len(rejected)}; the first: {rejected[0]['reason']})")
        elif not headers[i]:
            reasons.append(f"{topic} has no messages")
        elif choosers[i].broken:
            reasons.append(f"{topic} has {quality.label} and its stamp source is 'header'; use auto or receipt "
                           "(the log time stands in for the stamp)")
    if resampler is not None and resampler.refused:
        reasons.append(resampler.note)
    if not reasons and bad:
        reasons.append(f"{len(bad)} bad frame(s) were dropped ({sum(b['dropped'] == 'set' for b in bad)} of them "
                       "with their synchronized set)")
    if not reasons:
        reasons.append(f"received {stats['received']}, slop {config.sync.max_interval_ns} ns, stamps "
                       f"{[c.using for c in choosers]}: no three messages lie within the slop (check the topics, "
                       "the slop and whether the streams share a clock)")
    return "; ".join(reasons)


def _export_one(bag_dir: Path, out_root: Path, task: TaskSpec | str | None, config: ExportConfig,
                overwrite: bool, decode_threads: int = DECODE_THREADS) -> dict[str, Any]:
    started = time.perf_counter()
    annotation = load_annotation(bag_dir)
    task_spec = _resolve_task(task, annotation.task, str(bag_dir / "annotations.json"))
    validate_annotation(annotation, task_spec, source=str(bag_dir / "annotations.json"))
    episode = check_episode_id(annotation.episode, str(bag_dir / "annotations.json"))
    with BagReader(bag_dir) as bag:
        (rgb, left, right), stamps, sync_record = _synchronize(bag, config, decode_threads)
    bad_frames = {"policy": config.on_bad_frame, **sync_record.pop("bad_frames")}
    if bad_frames["count"] and config.on_bad_frame == "fail":
        raise BagError(_bad_frames_error(bag_dir, bad_frames["frames"]))
    ticks = stamps.max(axis=1)  # (T,) the set stamp: newest member
    targets = progress_targets(annotation, task_spec, ticks, config.ramp_frames,
                               conditional_ramp=config.conditional_targets == "ramp")
    active = active_skill_indices(annotation, task_spec, ticks)
    num_ticks = int(ticks.shape[0])
    span_s = (ticks[-1] - ticks[0]) / _NS_PER_S if num_ticks > 1 else 0.0
    meta = {
        "task": task_spec.name,
        "episode": episode,
        "source_bag": str(bag_dir.resolve()),
        "skill_names": list(task_spec.skill_names),
        "num_ticks": num_ticks,
        "tick_rate_hz": (num_ticks - 1) / span_s if span_s > 0 else 0.0,
        "rgb_size": list(config.rgb_size),
        "tactile_size": list(config.tactile_size),
        "ramp_frames": config.ramp_frames,
        "annotation": annotation.to_dict(),
        "sync": sync_record,
        "bad_frames": bad_frames,
        "export_config": config.fingerprint(),
    }
    arrays = {
        "rgb": rgb,
        "tactile_left": left,
        "tactile_right": right,
        "stamps_ns": stamps,
        "tick_stamps_ns": ticks.astype(np.int64),
        "targets": targets,
        "active": active,
    }
    path = write_episode(out_root, meta, arrays, overwrite=overwrite)
    return {
        "episode": episode,
        "bag": str(bag_dir),
        "dir": str(path),
        "num_ticks": num_ticks,
        "recording_s": sync_record["recording_s"],
        "export_s": time.perf_counter() - started,
        "bad_frames": bad_frames["frames"],
    }


def export_bag(
    bag_dir: str | Path,
    out_root: str | Path,
    task: TaskSpec | str | None = None,
    config: ExportConfig | None = None,
    overwrite: bool = False,
) -> Path:
    """Export one recording to ``<out_root>/<episode>``; returns the episode directory.

    ``task`` (a TaskSpec, a built-in name or a task YAML path) defaults to the annotation's task, which must
    then be a built-in one. Does not touch ``index.json``; use
    :func:`export_bags` (or :func:`.dataset.write_index`) for a dataset root. A bad annotation raises
    AnnotationError or TaskError, a bad recording (bad frames under ``on_bad_frame="fail"`` included)
    BagError, an existing episode without ``overwrite`` DatasetError.
    """
    result = _export_one(Path(bag_dir), Path(out_root), task, config or ExportConfig(), overwrite)
    return Path(result["dir"])


def _is_current(out_root: Path, episode: str, bag_dir: Path, config: ExportConfig) -> bool:
    """True if ``episode`` is complete in ``out_root``, from ``bag_dir`` and with ``config``'s settings."""
    path = out_root / episode
    if not (path / EPISODE_FILENAME).is_file():
        return False
    try:
        data = EpisodeData.open(path)
    except DatasetError:
        return False  # incomplete or damaged: export again
    if config.on_bad_frame == "fail" and (data.meta.get("bad_frames") or {}).get("count"):
        return False  # exported with bad frames skipped: under "fail" it is exported (and refused) again
    if data.meta.get("source_bag") != str(bag_dir.resolve()):
        raise DatasetError(
            f"{path}: episode {episode!r} was exported from {data.meta.get('source_bag')}, "
            f"not from {bag_dir} (two recordings with the same episode id?)"
        )
    return data.meta.get("export_config") == config.fingerprint()


def _worker_init() -> None:
    import cv2

    cv2.setNumThreads(1)  # one process per core already; cv2's own pool would oversubscribe


def export_bags(
    bags: Iterable[str | Path],
    out_root: str | Path,
    workers: int = 2,
    task: TaskSpec | str | None = None,
    config: ExportConfig | None = None,
    progress: bool = True,
    parallel_min_recording_s: float = 60.0,
    split: SplitRule | None = None,
    decode_threads: int = DECODE_THREADS,
) -> ExportReport:
    """Export many recordings (bag directories, or folders of them) into one dataset root.

    Episodes already complete with the same settings are skipped; ones exported with other settings are
    replaced. Worker processes are only started when the pending recordings total at least
    ``parallel_min_recording_s`` seconds: a worker costs ~0.7 s to start (interpreter + imports), about
    what exporting 30 s of recording takes, so below that one process is faster. Bags that fail with a :class:`SkillformerError` are reported and the rest still exported;
    ``index.json`` is rewritten atomically from every complete episode in the root, split by ``split``
    (default: the hash split at ``config.test_fraction``; named test episodes must each match an episode
    of the root or of the bags), and then, if any bag failed, a :class:`DatasetError` lists them.
    ``decode_threads``: threads per recording that decode its frames (1: none besides the reader's).
    ``task`` (a TaskSpec, a built-in name or a task YAML path) is resolved once, before anything starts,
    and so are the checks that stop the whole export: ConfigError for ``workers``, TaskError, BagError for a
    missing path or no bag found, AnnotationError, and DatasetError for an episode id in two bags or a named test
    episode matching nothing.
    """
    from tqdm import tqdm

    config = config or ExportConfig()
    split = split if split is not None else SplitRule(config.test_fraction)
    if task is not None:
        task = resolve_task(task)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    if isinstance(decode_threads, bool) or not isinstance(decode_threads, int) or decode_threads < 1:
        raise ConfigError(f"decode_threads must be an integer >= 1, got {decode_threads!r}")
    started = time.perf_counter()
    out_root = Path(out_root)
    bag_dirs = find_bags(bags)
    if not bag_dirs:
        raise BagError("no bags given")
    out_root.mkdir(parents=True, exist_ok=True)

    pending: list[Path] = []
    skipped: list[str] = []
    owner: dict[str, Path] = {}
    for bag_dir in bag_dirs:
        episode = check_episode_id(load_annotation(bag_dir).episode, str(bag_dir / "annotations.json"))
        if episode in owner:
            raise DatasetError(f"episode id {episode!r} appears in both {owner[episode]} and {bag_dir}")
        owner[episode] = bag_dir
        if _is_current(out_root, episode, bag_dir, config):
            skipped.append(episode)
        else:
            pending.append(bag_dir)
    split.check_matches(sorted(set(owner) | {m["episode"] for m in scan_episodes(out_root)}))

    exported: list[dict[str, Any]] = []
    failed: list[tuple[str, str]] = []
    bar = tqdm(total=len(pending), unit="bag", desc="export", disable=not progress)
    try:
        pending_s = sum(bag_duration_s(b) for b in pending)
        if workers == 1 or len(pending) <= 1 or pending_s < parallel_min_recording_s:
            for bag_dir in pending:
                try:
                    exported.append(_export_one(bag_dir, out_root, task, config, True, decode_threads))
                except SkillformerError as exc:
                    failed.append((str(bag_dir), str(exc)))
                bar.update(1)
        else:
            # spawn: workers start clean (no inherited cv2/BLAS thread state), the only safe default.
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(min(workers, len(pending)), mp_context=context,
                                     initializer=_worker_init) as pool:
                futures: dict[Future, Path] = {
                    pool.submit(_export_one, bag_dir, out_root, task, config, True, decode_threads): bag_dir
                    for bag_dir in pending
                }
                try:
                    remaining = set(futures)
                    while remaining:
                        done, remaining = wait(remaining, return_when=FIRST_COMPLETED)
                        for future in done:
                            try:
                                exported.append(future.result())
                            except SkillformerError as exc:
                                failed.append((str(futures[future]), str(exc)))
                            bar.update(1)
                except BaseException:
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise
    finally:
        bar.close()
        # Whatever happened, the index describes exactly the complete episodes now in the root.
        write_index(out_root, scan_episodes(out_root), rule=split)

    report = ExportReport(out_root, sorted(exported, key=lambda r: r["episode"]), skipped, failed,
                          time.perf_counter() - started)
    if failed:
        details = "; ".join(msg if msg.startswith(f"{bag}:") else f"{bag}: {msg}" for bag, msg in failed)
        raise DatasetError(f"{len(failed)} of {len(bag_dirs)} bags failed to export: {details}")
    return report
