"""Raw recordings (datamodules.raw) -> a τ LeRobot v3 data set, aligned on a uniform grid.

    python -m datamodules.convert --raw RAW_DIR --out OUT_DIR --fps 10 --task "insert the plug"
        [--tolerance-periods 1.5] [--joint-min-tolerance-s 0.05] [--max-gap-fraction 0.05] [--image-size 224]
        [--state-dim 8] [--action-dim 8] [--skip-bad] [--strict [--strict-max-gap-fraction 0]]
        [--overwrite] [--no-progress]

The raw format, the alignment rules and this report are documented in ``docs/raw_format.md``.

1. Scan (file headers and timestamps only): every episode is checked against the documented
   schema (``datamodules.raw``: state and action width, two tactile sensors of (3, H, W)
   float16/float32 maps, cameras as listed in meta.json, dtypes, strictly increasing float64
   timestamps ...). What the schema leaves free (robot type, the camera set and sizes, the tactile
   map size) must agree between episodes: the value most episodes share wins (ties: the earliest
   episode's), and an episode that differs is the one reported, whatever its position.
2. Per episode (sorted by directory name): values checked (finite; tactile within the data set's
   dtype, float16), streams aligned with ``datamodules.sync``, the episode rejected if a stream's gap
   fraction exceeds the threshold, otherwise streamed frame by frame into ``DatasetWriter``: camera
   frames are decoded in grid order and resized with padding (``datamodules.transforms.
   resize_with_pad``, as the policy does), tactile maps are read one frame at a time, so memory does
   not grow with the episode length.
3. ``meta/tau_provenance.json`` links every episode index to its raw episode (name, host clock of
   frame 0, per-stream counts) and lists the episodes not converted, with the reason.

The task of an episode is, in order of precedence: ``<episode>/episode.json``, ``RAW_DIR/tasks.json``,
``--task``, meta.json's ``task``.

Bad input raises a ``DataError`` naming file, episode, stream and value; the writer's temp
directory is removed and OUT_DIR is untouched. With ``--skip-bad`` such episodes are skipped and
listed instead. Rejected (too many gaps) episodes never abort. Exit codes: 0 the data set was
written; 1 bad input, a refused OUT_DIR, or no episode converted (nothing written); 2 a usage error;
3 ``--strict`` found a skipped or rejected episode or a stream with more gap-filled steps than
``--strict-max-gap-fraction`` (everything is reported, nothing written).

The output depends only on the inputs and the options (no wall-clock values), so a rerun with
``--overwrite`` reproduces the data and meta files byte for byte, but for the image statistics in
``meta/stats.json``, which are computed on the decoded videos (README: Videos). An existing OUT_DIR is refused
without ``--overwrite``; with it, only an empty directory or a τ data set (the writer's rule,
``datamodules.format.why_not_replaceable``) is replaced, never a folder holding anything else.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datamodules.errors import DataError, DatasetExistsError, EmptyEpisodeError, SchemaError
from datamodules.format.io import write_json
from datamodules.format.writer import why_not_replaceable
from datamodules.raw import (
    ACTION_DIM,
    JOINT_STREAMS,
    STATE_DIM,
    EpisodeHeader,
    FrameSource,
    RawEpisode,
    list_episodes,
    read_task_table,
)
from datamodules.sync import (
    EpisodeAlignment,
    StreamReport,
    SyncConfig,
    align_episode,
    interpolate_joints,
    stream_report,
)
from tau import sensors

PROVENANCE = "meta/tau_provenance.json"
PROVENANCE_VERSION = 1
EXIT_OK, EXIT_BAD_INPUT, EXIT_USAGE, EXIT_STRICT = 0, 1, 2, 3


@dataclass(frozen=True)
class ConvertConfig:
    """Args:
    raw_dir: the raw recording directory (one sub-directory per episode).
    out_dir: the data set to create.
    fps: output rate (integer: LeRobot frames sit on a 1/fps grid).
    task: task text for episodes without their own annotation (overrides meta.json's task).
    tolerance_periods: frame staleness tolerance in nominal periods (see datamodules.sync).
    joint_min_tolerance_s: floor under the joint streams' tolerance: they are interpolated, and at
        100 Hz 1.5 periods (15 ms) would make one late control tick a gap step (ours).
    max_gap_fraction: reject an episode if any stream has more gap steps than this fraction.
    image_size: store camera frames resized with padding to (image_size, image_size), as the
        policy's processor does; None keeps the recorded size.
    state_dim / action_dim: the documented widths of robot/joint_state and robot/leader_joints.
    skip_bad: skip (and list) episodes with bad input instead of aborting.
    strict: fail (nothing written, exit 3) if any episode was skipped or rejected, or any stream of a
        converted episode has more gap-filled steps than strict_max_gap_fraction.
    overwrite: replace an existing out_dir if it is empty or a τ data set (never anything else).
    progress: show a progress bar.
    """

    raw_dir: Path
    out_dir: Path
    fps: int = 10
    task: str | None = None
    tolerance_periods: float = 1.5
    joint_min_tolerance_s: float = 0.05
    max_gap_fraction: float = 0.05
    image_size: int | None = None
    state_dim: int = STATE_DIM
    action_dim: int = ACTION_DIM
    skip_bad: bool = False
    strict: bool = False
    strict_max_gap_fraction: float = 0.0
    overwrite: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("fps", "state_dim", "action_dim"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"ConvertConfig.{name}={value!r}; expected a positive integer")
        if self.task is not None and not self.task.strip():
            raise ValueError(f"ConvertConfig.task={self.task!r}; expected a non-empty string or None")
        size = self.image_size
        if size is not None and (isinstance(size, bool) or not isinstance(size, int) or size < 2 or size % 2):
            raise ValueError(f"ConvertConfig.image_size={size!r}; expected an even integer >= 2 (square, padded)")
        if not 0.0 <= self.strict_max_gap_fraction <= 1.0:
            raise ValueError(f"ConvertConfig.strict_max_gap_fraction={self.strict_max_gap_fraction!r}; expected [0, 1]")
        self.sync_config()  # validates tolerance and gap threshold

    def sync_config(self) -> SyncConfig:
        return SyncConfig(
            fps=float(self.fps),
            tolerance_periods=self.tolerance_periods,
            max_gap_fraction=self.max_gap_fraction,
            min_tolerance_s=dict.fromkeys(JOINT_STREAMS, self.joint_min_tolerance_s),
        )

    def options(self) -> dict:
        """The options that shape the data (recorded in the provenance file)."""
        names = ("fps", "tolerance_periods", "joint_min_tolerance_s", "max_gap_fraction", "image_size")
        names += ("state_dim", "action_dim")
        return {name: getattr(self, name) for name in names}


# ----------------------------------------------------------------------------- reports
@dataclass
class EpisodeReport:
    """What happened to one raw episode; status is "converted", "rejected" or "skipped"."""

    name: str
    status: str
    streams: dict[str, StreamReport] = field(default_factory=dict)
    frames_out: int = 0
    duration_s: float = 0.0
    reason: str | None = None
    episode_index: int | None = None
    task: str | None = None
    grid_start_s: float | None = None
    host_start_s: float | None = None
    recorder: dict[str, dict] = field(default_factory=dict)  # recording.json's counts, per stream

    @property
    def frames_in(self) -> dict[str, int]:
        return {s: r.frames_in for s, r in self.streams.items()}

    @property
    def gaps(self) -> dict[str, int]:
        return {s: r.gap_steps for s, r in self.streams.items()}

    def to_json(self) -> dict:
        out = {"raw_episode": self.name}
        if self.status == "converted":
            out.update(episode_index=self.episode_index, task=self.task, length=self.frames_out)
        else:
            out.update(status=self.status, reason=self.reason)
        if self.grid_start_s is not None:
            out.update(grid_start_s=self.grid_start_s, host_start_s=self.host_start_s)
        out["streams"] = {s: r.to_json() for s, r in self.streams.items()}
        for stream, counts in self.recorder.items():
            out["streams"].setdefault(stream, {})["recorder"] = counts
        return out


@dataclass
class ConversionReport:
    out_dir: Path
    episodes: list[EpisodeReport]
    wall_s: float = 0.0
    strict_problems: list[str] = field(default_factory=list)

    def with_status(self, status: str) -> list[EpisodeReport]:
        return [e for e in self.episodes if e.status == status]

    @property
    def recording_s(self) -> float:
        """Seconds of recording (common interval) of the converted episodes."""
        return sum(e.duration_s for e in self.with_status("converted"))


class StrictModeError(DataError):
    """--strict found skipped/rejected episodes or gap-filled steps beyond the threshold; nothing written."""

    def __init__(self, report: ConversionReport) -> None:
        super().__init__("--strict: " + "; ".join(report.strict_problems), file=report.out_dir)
        self.report = report


def strict_problems(reports: list[EpisodeReport], max_gap_fraction: float) -> list[str]:
    """Why --strict fails (empty: it passes)."""
    problems = [f"{r.status} {r.name}" for r in reports if r.status != "converted"]
    for r in reports:
        for stream, s in r.streams.items():
            if r.status == "converted" and s.gap_fraction > max_gap_fraction:
                problems.append(
                    f"{r.name} {stream}: {s.gap_steps} of {s.grid_steps} steps gap-filled "
                    f"({100 * s.gap_fraction:.1f}% > {100 * max_gap_fraction:g}%)"
                )
    return problems


# ----------------------------------------------------------------------------- schema across episodes
FREE_PARTS = ("robot_type", "cameras", "tactile map shape")


def free_schema(header: EpisodeHeader, image_size: int | None) -> dict:
    """What the documented schema leaves free and episodes of one data set must share."""
    cameras = tuple(sorted(header.cameras)) if image_size else tuple(sorted(header.cameras.items()))
    return {"robot_type": header.robot_type, "cameras": cameras, "tactile map shape": header.tactile_shape}


def reference_schema(headers: list[EpisodeHeader], image_size: int | None) -> dict:
    """Per part, the value most episodes share; ties go to the earliest episode's value."""
    reference = {}
    for part in FREE_PARTS:
        values = [free_schema(h, image_size)[part] for h in headers]
        counts = Counter(values)
        reference[part] = next(v for v in values if counts[v] == max(counts.values()))
    return reference


def schema_disagreement(
    header: EpisodeHeader, path: Path, reference: dict, headers: list[EpisodeHeader], image_size: int | None
) -> SchemaError | None:
    mine = free_schema(header, image_size)
    for part in FREE_PARTS:
        if mine[part] != reference[part]:
            sharing = [h.name for h in headers if free_schema(h, image_size)[part] == reference[part]]
            return SchemaError(
                f"episode {header.name!r} differs from the other episodes in its {part} "
                f"({len(sharing)} of {len(headers)} episodes, e.g. {sharing[:3]}, have the expected value)",
                file=path,
                key=part,
                value=mine[part],
                expected=reference[part],
            )
    return None


# ----------------------------------------------------------------------------- one episode
def episode_task(raw: RawEpisode, table: dict[str, str], flag: str | None) -> str:
    task = raw.task_annotation() or table.get(raw.name) or flag or raw.meta.task
    if not task:
        raise SchemaError(
            f"episode {raw.name!r} has no task: add episode.json, tasks.json, --task or meta.json 'task'",
            file=raw.path,
            key="task",
        )
    return task


def align(raw: RawEpisode, config: ConvertConfig, recorder: dict) -> tuple[EpisodeAlignment, dict[str, StreamReport]]:
    """Align the streams; the nominal rate of the drop report is meta.json's, else recording.json's."""
    events = {s: raw.event_times(s) for s in raw.meta.stream_names}
    try:
        alignment = align_episode(events, config.sync_config())
    except ValueError as err:
        raise EmptyEpisodeError(f"episode {raw.name!r}: {err}", file=raw.path) from err
    reports = {}
    for s in events:
        nominal = raw.meta.nominal_hz.get(s, recorder.get(s, {}).get("nominal_hz"))
        reports[s] = stream_report(alignment.streams[s], raw.timestamps(s), nominal)
    return alignment, reports


def pad_resize(image: np.ndarray, size: int) -> np.ndarray:
    """uint8 (H, W, 3) -> uint8 (size, size, 3) with the policy's resize_with_pad (aspect kept, black pad)."""
    import torch

    from datamodules.transforms import resize_with_pad, uint8_to_float

    x = uint8_to_float(torch.from_numpy(image))  # (3, H, W) in [0, 1]
    y = resize_with_pad(x, size).mul_(255.0).round_().clamp_(0, 255)  # (3, size, size)
    return y.to(torch.uint8).permute(1, 2, 0).contiguous().numpy()


def stream_frames(raw: RawEpisode, al: EpisodeAlignment, image_size: int | None, tactile_dtype: np.dtype):
    """Yield the writer's frames in grid order, one at a time; the cameras' frame counts are checked at the end."""
    state, action = (interpolate_joints(raw.event_times(s), raw.joints(s), al.grid) for s in JOINT_STREAMS)  # (T, D)
    convert = (lambda image: pad_resize(image, image_size)) if image_size else None
    cameras = {c: FrameSource(raw, c, convert) for c in raw.meta.cameras}
    tactile = {s: raw.tactile_frames(s) for s in raw.meta.tactile}
    try:
        for k in range(al.n_steps):
            frame = {
                f"observation.images.{c}": src.get(int(al.streams[src.stream].index[k])) for c, src in cameras.items()
            }
            for sensor, maps in tactile.items():
                i = int(al.streams[f"tactile/{sensor}"].index[k])
                frame[f"observation.tactile.{sensor}"] = maps.rows(i, i + 1)[0].astype(tactile_dtype)  # (3, H, W)
            frame["observation.state"], frame["action"] = state[k], action[k]
            yield frame
        for src in cameras.values():
            src.finish()
    finally:
        for src in cameras.values():
            src.close()


def recording_start(raw: RawEpisode) -> float:
    """The earliest host timestamp of any stream: when the raw episode's recording began."""
    return min(float(raw.timestamps(s)[0]) for s in raw.meta.stream_names)


# ----------------------------------------------------------------------------- output directory
def check_output(config: ConvertConfig) -> None:
    """Refuse an existing out_dir unless --overwrite, and even then unless it is empty or a τ data set."""
    out = config.out_dir
    if not out.exists():
        return
    if not config.overwrite:
        raise DatasetExistsError("output directory already exists (pass --overwrite to replace it)", file=out)
    if not out.is_dir():
        raise DatasetExistsError("output path exists and is not a directory; not replacing it", file=out)
    why = why_not_replaceable(out)  # the writer's rule (datamodules.format.writer), before any work
    if why is not None:
        raise DatasetExistsError(f"--overwrite replaces only a τ data set or an empty directory, and {why}", file=out)


# ----------------------------------------------------------------------------- the run
class Conversion:
    """One run: scan every episode, then convert the good ones into one writer."""

    def __init__(self, config: ConvertConfig) -> None:
        self.config = config
        self.table = read_task_table(config.raw_dir)
        self.paths = list_episodes(config.raw_dir)
        self.writer = None
        self.reports: dict[str, EpisodeReport] = {}
        unknown = sorted(set(self.table) - {p.name for p in self.paths})
        if unknown:
            raise SchemaError(
                "tasks.json names episodes that do not exist",
                file=config.raw_dir / "tasks.json",
                value=unknown,
                expected=[p.name for p in self.paths],
            )

    def run(self) -> ConversionReport:
        from tqdm import tqdm

        try:
            good = self.scan()
            self.writer = self.create_writer(good[0][1]) if good else None
            for path, _ in tqdm(good, desc="converting", unit="episode", disable=not self.config.progress):
                self.reports[path.name] = self.episode(path)
            return self.finish()
        except BaseException:
            if self.writer is not None and not self.writer.finalized:
                self.writer.abort()
            raise

    def bad(self, path: Path, err: DataError) -> None:
        if not self.config.skip_bad:
            raise err
        self.reports[path.name] = EpisodeReport(name=path.name, status="skipped", reason=str(err))

    def scan(self) -> list[tuple[Path, EpisodeHeader]]:
        """Check every episode's headers against the schema and each other; returns the good ones."""
        headers: list[tuple[Path, EpisodeHeader]] = []
        for path in self.paths:
            try:
                headers.append((path, RawEpisode(path).header(self.config.state_dim, self.config.action_dim)))
            except DataError as err:
                self.bad(path, err)
        all_headers = [h for _, h in headers]
        reference = reference_schema(all_headers, self.config.image_size) if headers else {}
        good = []
        for path, header in headers:
            err = schema_disagreement(header, path, reference, all_headers, self.config.image_size)
            if err is not None:
                self.bad(path, err)
            else:
                good.append((path, header))
        return good

    def create_writer(self, header: EpisodeHeader):
        """The data set's features from a good episode's header (all good episodes share them)."""
        from datamodules.format import DatasetWriter, tau_features
        from datamodules.stats import StatsMetaWriter

        size = self.config.image_size
        cameras = {c: (size, size) if size else hw for c, hw in sorted(header.cameras.items())}
        features = tau_features(
            cameras=cameras,
            tactile_shape=tuple(header.tactile_shape),
            state_dim=self.config.state_dim,
            action_dim=self.config.action_dim,
            stage=False,
        )
        self.tactile_dtype = np.dtype(features[sensors.TACTILE_KEYS[0]]["dtype"])
        return DatasetWriter.create(
            self.config.out_dir,
            fps=self.config.fps,
            features=features,
            robot_type=header.robot_type,
            overwrite=True,
            meta_writer=StatsMetaWriter(),
        )  # check_output already refused what must not be replaced

    def episode(self, path: Path) -> EpisodeReport:
        """Validate values, align, and stream one episode into the writer (or reject / skip it)."""
        try:
            raw = RawEpisode(path)
            raw.check_values(self.tactile_dtype)
            task = episode_task(raw, self.table, self.config.task)
            recorder = raw.recorder_counts()
            alignment, streams = align(raw, self.config, recorder)
            report = EpisodeReport(
                name=raw.name,
                status="rejected" if alignment.rejection else "converted",
                streams=streams,
                duration_s=alignment.n_steps / self.config.fps,  # each output frame stands for 1/fps
                reason=alignment.rejection,
                task=task,
                grid_start_s=float(alignment.grid[0]),
                host_start_s=recording_start(raw),
                recorder=recorder,
            )
            if report.status == "converted":
                for frame in stream_frames(raw, alignment, self.config.image_size, self.tactile_dtype):
                    self.writer.add_frame(frame, task=task)
                report.episode_index = self.writer.save_episode()
                report.frames_out = alignment.n_steps
            return report
        except DataError as err:
            self.writer.clear_episode()
            self.bad(path, err)
            return self.reports[path.name]

    def finish(self) -> ConversionReport:
        reports = [self.reports[p.name] for p in self.paths]
        report = ConversionReport(self.config.out_dir, reports)
        if self.config.strict:
            report.strict_problems = strict_problems(reports, self.config.strict_max_gap_fraction)
        if not report.with_status("converted"):
            reasons = "; ".join(f"{r.name}: {r.status} ({r.reason})" for r in reports)
            raise EmptyEpisodeError(f"no episode could be converted: {reasons}", file=self.config.raw_dir)
        if report.strict_problems:
            self.writer.abort()
            raise StrictModeError(report)
        self.writer.finalize()
        write_json(self.config.out_dir / PROVENANCE, self.provenance(reports))
        return report

    def provenance(self, reports: list[EpisodeReport]) -> dict:
        """meta/tau_provenance.json: episode index -> raw episode; what was not converted, and why."""
        return {
            "format_version": PROVENANCE_VERSION,
            "converter": "datamodules.convert",
            "raw_dir": str(self.config.raw_dir),
            "options": self.config.options(),
            "time_base": "host-monotonic seconds; frame i of an episode is at grid_start_s + i / fps (event time)",
            "episodes": [r.to_json() for r in reports if r.status == "converted"],
            "not_converted": [r.to_json() for r in reports if r.status != "converted"],
        }


def convert(config: ConvertConfig) -> ConversionReport:
    """Convert a raw directory; raises DataError on bad input (unless skip_bad), on a refused out_dir,
    and (StrictModeError, carrying the report) when --strict fails."""
    check_output(config)
    start = time.perf_counter()
    try:
        report = Conversion(config).run()
    except StrictModeError as err:
        err.report.wall_s = time.perf_counter() - start
        raise
    report.wall_s = time.perf_counter() - start
    return report


# ----------------------------------------------------------------------------- summary
SHORT = {"cameras/": "", "tactile/": "tac_", "robot/joint_state": "state", "robot/leader_joints": "leader"}


def short_name(stream: str) -> str:
    for prefix, replacement in SHORT.items():
        if stream.startswith(prefix):
            return replacement + stream[len(prefix) :]
    return stream


def summary_table(report: ConversionReport):
    """One row per episode; a stream cell reads "frames in/expected/gap steps"."""
    from rich.table import Table

    streams = list(dict.fromkeys(s for ep in report.episodes for s in ep.streams))
    table = Table(
        title=f"conversion into {report.out_dir} (stream cells: frames in/expected at nominal rate/gap steps)"
    )
    for column in ("episode", "status", "s", "out", *map(short_name, streams), "reason"):
        table.add_column(column, overflow="fold")
    for ep in report.episodes:
        cells = [
            f"{ep.streams[s].frames_in}/{ep.streams[s].expected}/{ep.streams[s].gap_steps}" if s in ep.streams else ""
            for s in streams
        ]
        table.add_row(ep.name, ep.status, f"{ep.duration_s:.1f}", str(ep.frames_out), *cells, ep.reason or "")
    return table


def summary_lines(report: ConversionReport) -> list[str]:
    """One summary line (N converted, rejected, skipped of M; drops, gap-filled steps), then one line
    per rejected or skipped episode with its reason."""
    done = report.with_status("converted")
    speed = report.recording_s / report.wall_s if report.wall_s > 0 else float("nan")
    streams = [r for e in done for r in e.streams.values()]
    recorded = [c for e in done for c in e.recorder.values()]
    by_recorders = (
        f" ({sum(c['drops'] for c in recorded)} dropped and {sum(c['rejected'] for c in recorded)} rejected "
        "by the recorders)"
        if recorded
        else ""
    )
    lines = [
        f"{len(done)} converted, {len(report.with_status('rejected'))} rejected, "
        f"{len(report.with_status('skipped'))} skipped of {len(report.episodes)} episodes; "
        f"{sum(e.frames_out for e in done)} frames, {report.recording_s:.1f} s of recording in {report.wall_s:.1f} s "
        f"({speed:.1f} s/s); {sum(r.dropped for r in streams)} frames dropped{by_recorders} and "
        f"{sum(r.gap_steps for r in streams)} grid steps gap-filled in the converted episodes"
    ]
    lines += [f"  {e.status} {e.name}: {e.reason}" for e in report.episodes if e.status != "converted"]
    return lines


def print_summary(report: ConversionReport, console=None) -> None:
    from rich.console import Console

    console = console or Console()
    console.print(summary_table(report))
    print("\n".join(summary_lines(report)), flush=True)  # plain print: lines a script can grep, never wrapped
    if report.strict_problems:
        print(f"--strict failed, nothing written: {'; '.join(report.strict_problems)}", flush=True)


# ----------------------------------------------------------------------------- command line
def parse_image_size(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--image-size {text!r}: expected one integer N (frames are padded to N x N, as the policy sees them)"
        ) from None


def parse_args(argv: list[str] | None) -> ConvertConfig:
    parser = argparse.ArgumentParser(
        prog="python -m datamodules.convert",
        description=__doc__.split("\n")[0],
        epilog="exit codes: 0 written; 1 bad input / refused output / nothing converted; 2 usage; 3 --strict failed",
    )
    parser.add_argument("--raw", type=Path, required=True, help="raw recording directory")
    parser.add_argument("--out", type=Path, required=True, help="data set directory to create")
    parser.add_argument("--fps", type=int, default=10)
    parser.add_argument("--task", default=None, help="task for episodes without episode.json / tasks.json")
    parser.add_argument("--tolerance-periods", type=float, default=1.5)
    parser.add_argument("--joint-min-tolerance-s", type=float, default=0.05, help="floor of the joints' tolerance")
    parser.add_argument("--max-gap-fraction", type=float, default=0.05)
    parser.add_argument("--image-size", type=parse_image_size, default=None, help="N: resize with padding to NxN")
    parser.add_argument("--state-dim", type=int, default=STATE_DIM, help="width of robot/joint_state")
    parser.add_argument("--action-dim", type=int, default=ACTION_DIM, help="width of robot/leader_joints")
    parser.add_argument("--skip-bad", action="store_true", help="skip and list bad episodes instead of aborting")
    parser.add_argument("--strict", action="store_true", help="exit 3, writing nothing, if anything was not clean")
    parser.add_argument("--strict-max-gap-fraction", type=float, default=0.0, help="gap-filled steps --strict allows")
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it is a τ data set or empty")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        return ConvertConfig(
            raw_dir=args.raw,
            out_dir=args.out,
            fps=args.fps,
            task=args.task,
            tolerance_periods=args.tolerance_periods,
            joint_min_tolerance_s=args.joint_min_tolerance_s,
            max_gap_fraction=args.max_gap_fraction,
            image_size=args.image_size,
            state_dim=args.state_dim,
            action_dim=args.action_dim,
            skip_bad=args.skip_bad,
            strict=args.strict,
            strict_max_gap_fraction=args.strict_max_gap_fraction,
            overwrite=args.overwrite,
            progress=not args.no_progress,
        )
    except ValueError as err:
        parser.error(str(err))


def main(argv: list[str] | None = None) -> int:
    config = parse_args(argv)
    try:
        report = convert(config)
    except StrictModeError as err:
        print_summary(err.report)
        return EXIT_STRICT
    except DataError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print_summary(report)
    return EXIT_OK


if __name__ == "__main__":
    raise SystemExit(main())
