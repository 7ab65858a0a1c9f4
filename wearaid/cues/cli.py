"""``wearaid cues ...``: hear the cues before a walk (preview, demo) and size the bank.

Both ``preview`` and ``demo`` drive the real :class:`CuePlayer` with a scripted hazard
timeline into the ``wav`` sink, so what they write is exactly what the walker would hear from
the same profiles, repeats and phrases included.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.audio.registry import open_audio_sink
from wearaid.audio.simpleaudio_sink import SimpleaudioSink
from wearaid.audio.wav_sink import WavSink, read_wav
from wearaid.config import Config, load_config
from wearaid.cues.bank import build_bank
from wearaid.cues.player import CueEvent, CuePlayer
from wearaid.errors import ConfigError
from wearaid.hazards.types import Hazard, HazardType

#: Bearings the demo visits for each hazard type.
DEMO_BEARINGS_DEG = (-60.0, 0.0, 60.0)


@dataclass(frozen=True)
class Segment:
    """A stretch of a scripted timeline: one hazard held still (or nothing, for a gap)."""

    start_s: float
    hold_s: float
    hazard: Hazard | None


def run_timeline(
    player: CuePlayer, segments: Sequence[Segment], frame_rate_hz: float
) -> list[CueEvent]:
    """Drive ``player`` frame by frame through ``segments``; return every event.

    A frame's hazards are those of the segments that cover its time.
    """
    end_s = max((s.start_s + s.hold_s for s in segments), default=0.0)
    events: list[CueEvent] = []
    n_frames = int(np.ceil(end_s * frame_rate_hz)) + 1
    for i in range(n_frames):
        t = i / frame_rate_hz
        hazards = [
            s.hazard
            for s in segments
            if s.hazard is not None and s.start_s <= t < s.start_s + s.hold_s
        ]
        events.extend(player.update(hazards, t))
    events.extend(player.silence(n_frames / frame_rate_hz))
    return events


def _load(path: str | None) -> Config:
    return load_config(Path(path) if path is not None else None)


def _hazard(kind: HazardType, distance_m: float, bearing_deg: float, track_id: int) -> Hazard:
    return Hazard(
        type=kind,
        distance_m=distance_m,
        bearing_deg=bearing_deg,
        height_m=0.0,
        extent_m=0.5,
        confidence=1.0,
        track_id=track_id,
    )


def _print_events(events: Sequence[CueEvent]) -> None:
    print(f"{'t_s':>7}  {'event':5}  {'key':28}  {'bearing':>7}  {'dist_m':>6}  reason")
    for e in events:
        print(
            f"{e.t_s:7.3f}  {e.kind:5}  {e.key:28}  {e.bearing_deg:7.1f}  "
            f"{e.distance_m:6.2f}  {e.reason}"
        )


def _play_file(config: Config, wav: Path) -> None:
    """Play a written WAV through ``audio.backend`` (the instructor's ear), then return."""
    stereo, rate = read_wav(wav)
    if rate != config.audio.sample_rate_hz or stereo.shape[1] != 2:
        raise ConfigError(
            f"audio.sample_rate_hz: {wav} is {rate} Hz, {stereo.shape[1]} channel(s); "
            f"expected {config.audio.sample_rate_hz!r} Hz stereo"
        )
    with open_audio_sink(config, out_dir=wav.parent / f"{wav.stem}.played") as sink:
        voice = sink.play(stereo, key=wav.name, now_s=0.0)
        print(f"playing {voice.duration_s:.1f} s on {config.audio.backend}", file=sys.stderr)
        if isinstance(sink, SimpleaudioSink):
            sink.wait_done()


def _preview(args: argparse.Namespace) -> int:
    config = _load(args.config)
    try:
        kind = HazardType(args.hazard)
    except ValueError:
        raise ConfigError(
            f"--hazard: expected one of {', '.join(t.value for t in HazardType)}, "
            f"got {args.hazard!r}"
        ) from None
    out = Path(args.out)
    fs = config.audio.sample_rate_hz
    with WavSink(out, out.with_suffix(".jsonl"), fs) as sink:
        player = CuePlayer(config.cues, sink, profiles=[kind.value])
        print(
            f"bank: {player.report.buffers} buffers, {player.report.bytes / 1e6:.1f} MB, "
            f"built in {player.report.build_s:.2f} s",
            file=sys.stderr,
        )
        if player.report.speech_problem:
            print(f"warning: {player.report.speech_problem}", file=sys.stderr)
        hazard = _hazard(kind, args.distance, args.bearing, 1)
        events = run_timeline(player, [Segment(0.0, args.seconds, hazard)], args.frame_rate)
    if not events:
        print(
            f"{kind.value} at {args.distance} m, {args.bearing} deg is not cued (beyond the "
            f"profile's range or not ahead); {out} is silent",
            file=sys.stderr,
        )
    if args.json:
        print(json.dumps([asdict(e) for e in events], indent=2))
    else:
        _print_events(events)
        print(f"# wrote {out} and {out.with_suffix('.jsonl')}", file=sys.stderr)
    if args.play:
        _play_file(config, out)
    return 0


def demo_segments(config: Config, hold_s: float, gap_s: float) -> list[Segment]:
    """A tour: each hazard type far then near, at each of :data:`DEMO_BEARINGS_DEG`."""
    segments: list[Segment] = []
    t = 0.0
    for track, kind in enumerate(HazardType, start=1):
        distances = config.cues.profiles[kind.value].urgency.distances_m
        # Inside the outermost level, then inside the innermost: the least and most urgent.
        for distance_m in (0.9 * distances[0], 0.9 * distances[-1]):
            for bearing in DEMO_BEARINGS_DEG:
                # The first segment of a type is longer: its phrase follows the first burst.
                hold = hold_s * 2 if not segments or segments[-1].hazard is None else hold_s
                segments.append(Segment(t, hold, _hazard(kind, distance_m, bearing, track)))
                t += hold
        segments.append(Segment(t, gap_s, None))
        t += gap_s
    return segments


def draw_waveforms(
    stereo: NDArray[np.int16],
    sample_rate_hz: int,
    marks: Sequence[tuple[float, str]],
    width_px: int = 1800,
    strip_px: int = 220,
) -> NDArray[np.uint8]:
    """Both channels as min/max envelopes, one strip each, with labelled time marks.

    Parameters
    ----------
    stereo : (N, 2) int16, (left, right)
    sample_rate_hz : its rate
    marks : (time s, label) drawn as vertical lines across both strips

    Returns
    -------
    (2 strip_px + 40, width_px, 3) uint8 BGR image
    """
    height = 2 * strip_px + 40
    img = np.full((height, width_px, 3), 255, np.uint8)
    n = stereo.shape[0]
    if n == 0:
        return img
    edges = np.linspace(0, n, width_px + 1).astype(int)
    colours = ((200, 80, 0), (0, 60, 200))
    for ch, name in enumerate(("left", "right")):
        top = 20 + ch * strip_px
        mid = top + strip_px // 2
        cv2.line(img, (0, mid), (width_px - 1, mid), (210, 210, 210), 1)
        x = stereo[:, ch].astype(np.float64) / 32768.0
        for col in range(width_px):
            seg = x[edges[col] : max(edges[col + 1], edges[col] + 1)]
            lo, hi = float(seg.min()), float(seg.max())
            y0 = int(mid - hi * (strip_px // 2 - 4))
            y1 = int(mid - lo * (strip_px // 2 - 4))
            cv2.line(img, (col, y0), (col, y1), colours[ch], 1)
        cv2.putText(img, name, (5, top + 15), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    duration_s = n / sample_rate_hz
    for t_s, label in marks:
        col = int(t_s / duration_s * (width_px - 1))
        cv2.line(img, (col, 20), (col, height - 20), (120, 120, 120), 1)
        cv2.putText(img, label, (col + 2, height - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1)
    return img


def _demo(args: argparse.Namespace) -> int:
    config = _load(args.config)
    out = Path(args.out)
    fs = config.audio.sample_rate_hz
    segments = demo_segments(config, args.hold, args.gap)
    with WavSink(out, out.with_suffix(".jsonl"), fs) as sink:
        player = CuePlayer(config.cues, sink)
        report = player.report
        print(
            f"bank: {report.buffers} buffers, {report.bytes / 1e6:.1f} MB, "
            f"built in {report.build_s:.2f} s",
            file=sys.stderr,
        )
        if report.speech_problem:
            print(f"warning: {report.speech_problem}", file=sys.stderr)
        events = run_timeline(player, segments, args.frame_rate)
    stereo, rate = read_wav(out)
    origin = next((e.t_s for e in events if e.kind == "start"), 0.0)
    marks: list[tuple[float, str]] = []
    for s in segments:
        if s.hazard is not None and (not marks or marks[-1][1] != s.hazard.type.value):
            marks.append((s.start_s - origin, s.hazard.type.value))
    png = out.with_suffix(".png")
    if not cv2.imwrite(str(png), draw_waveforms(stereo, rate, marks)):
        raise ConfigError(f"--out: cannot write the waveform image {str(png)!r}")
    if args.json:
        print(json.dumps([asdict(e) for e in events], indent=2))
    else:
        print(f"{'t_s':>6}  {'hazard':14}  {'bearing':>7}  {'dist_m':>6}  {'starts':>6}")
        for seg in segments:
            if seg.hazard is None:
                continue
            end_s = seg.start_s + seg.hold_s
            n = sum(1 for e in events if e.kind == "start" and seg.start_s <= e.t_s < end_s)
            print(
                f"{seg.start_s:6.2f}  {seg.hazard.type.value:14}  {seg.hazard.bearing_deg:7.1f}  "
                f"{seg.hazard.distance_m:6.2f}  {n:6d}"
            )
        print(
            f"# wrote {out} ({stereo.shape[0] / rate:.1f} s), {png}, {out.with_suffix('.jsonl')}",
            file=sys.stderr,
        )
    if args.play:
        _play_file(config, out)
    return 0


def _bank(args: argparse.Namespace) -> int:
    config = _load(args.config)
    report = build_bank(config.cues, config.audio.sample_rate_hz).report
    if args.json:
        print(json.dumps(asdict(report), indent=2))
        return 0
    print(f"{'buffers':>20}  {report.buffers}")
    print(f"{'memory':>20}  {report.bytes / 1e6:.1f} MB")
    print(f"{'build time':>20}  {report.build_s:.2f} s")
    print(f"{'bearing bins':>20}  {report.bearing_bins}")
    print(f"{'phrase buffers':>20}  {report.phrases_rendered}")
    print(f"{'phrases missing':>20}  {', '.join(report.phrases_missing) or '-'}")
    print(f"{'speech problem':>20}  {report.speech_problem or '-'}")
    print(f"{'clipped samples':>20}  {report.clipped_samples}")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``wearaid cues`` and its sub-commands."""
    cues = sub.add_parser("cues", help="preview and tune the audio cues")
    cues_sub = cues.add_subparsers(dest="cues_command", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--config", help="config file (default: config/default.yaml)")
        p.add_argument("--json", action="store_true", help="print JSON instead of a table")

    def playable(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--play", action="store_true", help="then play the WAV through audio.backend"
        )

    preview = cues_sub.add_parser("preview", help="render one hazard's cue as heard to a WAV")
    preview.add_argument(
        "--hazard", required=True, help=f"one of {', '.join(t.value for t in HazardType)}"
    )
    preview.add_argument("--bearing", type=float, required=True, help="degrees, + right")
    preview.add_argument("--distance", type=float, required=True, help="metres")
    preview.add_argument("--out", required=True, help="the WAV to write (a .jsonl log beside)")
    preview.add_argument("--seconds", type=float, default=3.0, help="how long the hazard stays")
    preview.add_argument("--frame-rate", type=float, default=15.0, help="frames per second")
    common(preview)
    playable(preview)
    preview.set_defaults(func=_preview)

    demo = cues_sub.add_parser(
        "demo", help="a tour of every hazard type at several bearings and distances"
    )
    demo.add_argument("--out", required=True, help="the WAV to write (.png and .jsonl beside)")
    demo.add_argument("--hold", type=float, default=1.0, help="seconds per stop of the tour")
    demo.add_argument("--gap", type=float, default=0.5, help="silence between hazard types")
    demo.add_argument("--frame-rate", type=float, default=15.0, help="frames per second")
    common(demo)
    playable(demo)
    demo.set_defaults(func=_demo)

    bank = cues_sub.add_parser("bank", help="render the cue bank; print its size and cost")
    common(bank)
    bank.set_defaults(func=_bank)
