"""MCAP recording of runs: the recorder, the simulation probe, the reader.

::

    from khsim.sinks.recording import Recorder, SimProbe, interrupt_on_sigterm, open_recording
    with interrupt_on_sigterm(), Recorder(path, scenario, seed=1, clock_mode="virtual") as rec:
        SimProbe(sim, [rec.write]).attach()
        sim.step(10.0)
    print(open_recording(path).summary())

Topics and schemas: :mod:`khsim.sinks.recording.schemas`.
"""

from __future__ import annotations

from khsim.base.signals import interrupt_on_sigterm
from khsim.sinks.recording.probe import SimProbe
from khsim.sinks.recording.reader import Recording, open_recording, read_messages
from khsim.sinks.recording.writer import Recorder, RecordingError, default_recording_path

__all__ = [
    "Recorder",
    "RecordingError",
    "Recording",
    "SimProbe",
    "default_recording_path",
    "interrupt_on_sigterm",
    "open_recording",
    "read_messages",
]
