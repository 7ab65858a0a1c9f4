"""The cue player: the daemon's once-per-frame call from hazards to sound.

It owns the bank and the policy state, and turns the policy's decisions into sink calls. The
per-frame path looks buffers up and hands them over; rendering happens only in the
constructor and in :meth:`CuePlayer.reload`.
"""

from __future__ import annotations

import logging
from collections.abc import Collection, Sequence
from dataclasses import dataclass, replace
from typing import Literal

from wearaid.audio.base import AudioSink, Voice
from wearaid.cues.bank import BankReport, CueBank, PhraseCache, build_bank
from wearaid.cues.config import STATUS_CUES, CuesConfig
from wearaid.cues.policy import PolicyState, Sounding, plan_cues
from wearaid.errors import ConfigError
from wearaid.hazards.types import Hazard

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CueEvent:
    """One start or stop, as the daemon logs it.

    Attributes
    ----------
    kind : ``"start"`` or ``"stop"``
    t_s : the frame time it happened at
    key : the bank key (``step_down/L2/+30``, ``step_down/phrase/+30``, ``vision_offline``)
    name : the hazard type or status
    track_id : the hazard's track id (0 untracked or a status)
    bearing_deg, distance_m : the hazard's, when it was decided (0 for a status)
    level : urgency level (0 for a status)
    reason : why a cue stopped (``superseded``, ``gone``, ``more_urgent``, ``silenced``), or
        what a start is (``cue``, ``phrase``, ``status``)
    """

    kind: Literal["start", "stop"]
    t_s: float
    key: str
    name: str
    track_id: int
    bearing_deg: float
    distance_m: float
    level: int
    reason: str


def _event(kind: Literal["start", "stop"], s: Sounding, t_s: float, reason: str) -> CueEvent:
    h = s.target.hazard
    return CueEvent(
        kind, t_s, s.key, h.type.value, h.track_id, h.bearing_deg, h.distance_m,
        s.target.level, reason,
    )  # fmt: skip


class CuePlayer:
    """Hazards in, spatialized cues out.

    Parameters
    ----------
    config : the ``cues`` section
    sink : where the sound goes (the player does not close it)
    sample_rate_hz : rate to render at (default: the sink's)
    profiles : render only these profiles (a preview); None renders all, which the daemon needs

    Raises
    ------
    ConfigError
        A profile cannot be rendered at this rate.
    """

    def __init__(
        self,
        config: CuesConfig,
        sink: AudioSink,
        sample_rate_hz: int | None = None,
        *,
        profiles: Collection[str] | None = None,
    ) -> None:
        self.sink = sink
        self.sample_rate_hz = sample_rate_hz if sample_rate_hz is not None else sink.sample_rate_hz
        self._phrases: PhraseCache = {}
        self._config = config
        self._only = profiles
        self._bank = build_bank(
            config, self.sample_rate_hz, only=profiles, phrase_cache=self._phrases
        )
        self._state = PolicyState()
        self._voices: dict[str, Voice] = {}
        self._status_voices: list[Voice] = []

    @property
    def config(self) -> CuesConfig:
        """The cue configuration in force."""
        return self._config

    @property
    def bank(self) -> CueBank:
        """The buffers in force."""
        return self._bank

    @property
    def report(self) -> BankReport:
        """Size, memory and build time of the bank in force."""
        return self._bank.report

    @property
    def state(self) -> PolicyState:
        """The policy's state after the latest update."""
        return self._state

    def update(self, hazards: Sequence[Hazard], now_s: float) -> list[CueEvent]:
        """Apply one frame's hazards: stop what must stop, start what must start.

        Parameters
        ----------
        hazards : this frame's hazards
        now_s : this frame's time, on the clock the sink is given (monotonic)

        Returns
        -------
        the stops, then the starts, of this frame

        Raises
        ------
        DeviceError
            The sink failed to start a cue. The player stays usable (give it a new sink with
            :meth:`use_sink`); the failed cue is not counted as sounding.
        """
        previous = self._state
        plan = plan_cues(
            hazards,
            now_s,
            self._state,
            self._config,
            duration_s=self._bank.duration_s,
            has_key=self._bank.__contains__,
        )
        events: list[CueEvent] = []
        for stop in plan.stops:
            voice = self._voices.pop(stop.sounding.identity, None)
            if voice is not None:
                self.sink.stop(voice, now_s=now_s)
            events.append(_event("stop", stop.sounding, now_s, stop.reason))
        new_ids = {start.target.identity for start in plan.starts}
        # Voices of bursts that ended by themselves are no longer ours to stop.
        live = {s.identity for s in plan.state.sounding}
        self._voices = {i: v for i, v in self._voices.items() if i in live}
        self._state = plan.state
        for start in plan.starts:
            identity = start.target.identity
            sounding = next(s for s in plan.state.sounding if s.identity == identity)
            try:
                voice = self.sink.play(self._bank.buffer(start.key), key=start.key, now_s=now_s)
            except OSError:
                # What did not play is neither sounding nor remembered as cued, so it is
                # started again on the next update (on a new sink, after use_sink).
                failed = new_ids - set(self._voices)
                memory = dict(self._state.memory)
                for identity in failed:
                    if identity in previous.memory:
                        memory[identity] = previous.memory[identity]
                    else:
                        memory.pop(identity, None)
                self._state = PolicyState(
                    tuple(s for s in self._state.sounding if s.identity not in failed), memory
                )
                raise
            self._voices[identity] = voice
            events.append(_event("start", sounding, now_s, "phrase" if start.is_phrase else "cue"))
        return events

    def announce(self, status: str, now_s: float) -> CueEvent:
        """Play a status cue (``vision_offline``, ...) now, centred, whatever else is sounding.

        Raises
        ------
        ValueError
            ``status`` is not one of :data:`STATUS_CUES`.
        DeviceError
            The sink failed.
        """
        if status not in STATUS_CUES:
            raise ValueError(f"status: expected one of {', '.join(STATUS_CUES)}, got {status!r}")
        self._status_voices = [v for v in self._status_voices if v.end_s > now_s]
        voice = self.sink.play(self._bank.buffer(status), key=status, now_s=now_s)
        self._status_voices.append(voice)
        return CueEvent("start", now_s, status, status, 0, 0.0, 0.0, 0, "status")

    def silence(self, now_s: float) -> list[CueEvent]:
        """Stop every hazard cue now (the policy starts afresh at the next update)."""
        events = []
        for s in self._state.sounding:
            voice = self._voices.pop(s.identity, None)
            if voice is not None and s.end_s > now_s:
                self.sink.stop(voice, now_s=now_s)
                events.append(_event("stop", s, now_s, "silenced"))
        self._state = replace(self._state, sounding=())
        return events

    @property
    def phrase_cache(self) -> PhraseCache:
        """Spoken phrases already rendered (pass to :func:`build_bank` to reuse them)."""
        return self._phrases

    def reload(self, config: CuesConfig, *, bank: CueBank | None = None) -> BankReport:
        """Rebuild the bank from ``config``; on failure the old bank and config stay in force.

        Sounding cues play on (the sink holds their samples); the policy's memory is kept so a
        reload does not re-announce every hazard.

        Parameters
        ----------
        config : the new ``cues`` section
        bank : a bank already built from ``config`` (e.g. on a worker thread with
            ``build_bank(config, player.sample_rate_hz, phrase_cache=player.phrase_cache)``,
            so the frame loop does not stall for the ~1 s a full build takes); None builds here

        Raises
        ------
        ConfigError
            The new profiles cannot be rendered; nothing changed.
        ValueError
            ``bank`` was built from another config or at another rate.
        """
        if bank is not None:
            if bank.config != config or bank.report.sample_rate_hz != self.sample_rate_hz:
                raise ValueError(
                    f"bank: expected a bank of this config at {self.sample_rate_hz} Hz, got one "
                    f"at {bank.report.sample_rate_hz} Hz"
                    + ("" if bank.config == config else " of another config")
                )
        else:
            try:
                bank = build_bank(
                    config, self.sample_rate_hz, only=self._only, phrase_cache=self._phrases
                )
            except ConfigError:
                log.warning("cue reload rejected; keeping the previous profiles")
                raise
        self._bank = bank
        self._config = config
        return bank.report

    def use_sink(self, sink: AudioSink) -> None:
        """Play on ``sink`` from now on (after a DeviceError); it must have the same rate."""
        if sink.sample_rate_hz != self.sample_rate_hz:
            raise ValueError(
                f"sink.sample_rate_hz: expected {self.sample_rate_hz}, got {sink.sample_rate_hz!r}"
            )
        self.sink = sink
        self._voices.clear()
        self._status_voices.clear()
        self._state = replace(self._state, sounding=())

    def close(self, now_s: float | None = None) -> None:
        """Stop this player's voices at ``now_s`` (None: let them finish); idempotent.

        The sink stays open: its owner closes it.
        """
        if now_s is not None and not self.sink.closed:
            for voice in [*self._voices.values(), *self._status_voices]:
                self.sink.stop(voice, now_s=now_s)
        self._voices.clear()
        self._status_voices.clear()
        self._state = replace(self._state, sounding=())
