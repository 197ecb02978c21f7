"""The session recording: one rosbag2-compatible MCAP file per run.

``messages``  one field table per message: the single definition of every layout
``cdr``       the CDR encoder and decoder compiled from those tables
``channels``  topics, their message types, the format version
``writer``    :class:`McapRecorder`, the recorder a run writes to (off the control tick)
``reader``    :func:`open_session`: every check, damage stepped over where nothing is lost
``walk``      the compiled walk over a chunk's tick and frame records
``recorder``  what a run hands its recorder (the protocol, :class:`NullRecorder`)
``msg/``      the tactcal_msgs ``.msg`` files, made from the tables
              (:func:`tactcal.recording.messages.write_msg_files`)
"""

from tactcal.recording.errors import EndOfRecording, RecordingError, SessionError
from tactcal.recording.reader import FrameSample, Session, SessionEvent, open_session
from tactcal.recording.recorder import (
    STATE_EVENT,
    NullRecorder,
    Recorder,
    state_from_record,
    state_record,
)
from tactcal.recording.writer import McapRecorder, default_session_path, session_dir

__all__ = ["STATE_EVENT", "EndOfRecording", "FrameSample", "McapRecorder", "NullRecorder",
           "Recorder", "RecordingError", "Session", "SessionError", "SessionEvent",
           "default_session_path", "open_session", "session_dir", "state_from_record",
           "state_record"]
