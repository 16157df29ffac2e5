"""MCAP recording of runs: the recorder, the simulation probe, the reader.

::

    from khsim.recording import Recorder, SimProbe, interrupt_on_sigterm, open_recording
    with interrupt_on_sigterm(), Recorder(path, scenario, seed=1, clock_mode="virtual") as rec:
        SimProbe(sim.robots, [rec.write]).attach(sim)
        sim.step(10.0)
    print(open_recording(path).summary())

Topics and schemas: :mod:`khsim.recording.schemas`.
"""

from __future__ import annotations

from khsim.recording.probe import SimProbe
from khsim.recording.reader import Recording, open_recording, read_messages
from khsim.recording.writer import Recorder, RecordingError, default_recording_path
from khsim.signals import interrupt_on_sigterm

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
