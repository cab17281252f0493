"""One exception root for the package.

Every error that bad input can cause is an :class:`OcpDanceError` whose message is one line
naming the file, the field and what was expected. The CLI prints that line and exits non-zero.
"""

from __future__ import annotations


class OcpDanceError(Exception):
    """Root of every error raised on purpose by ocp-dance."""


class InputError(OcpDanceError):
    """A file or argument given by the user is unusable.

    Args:
        source: file (or argument) concerned.
        field: the field, marker, key or part of the file that is wrong ('' if the whole).
        expected: what was expected, and what was found.
    """

    def __init__(self, source: object, field: str, expected: str):
        self.source = str(source)
        self.field = field
        self.expected = expected
        where = self.source + (f": {field}" if field else "")
        super().__init__(f"{where}: {expected}")


class CaptureError(InputError):
    """A motion-capture file cannot be read or lacks what is needed."""


class TaskFormatError(InputError):
    """A task-sequence JSON file does not follow ``ocp-dance/tasks@1``."""


class ProblemDefinitionError(InputError):
    """A problem TOML file is invalid."""


class RobotNotFound(OcpDanceError):
    """The robot name is not in the registry; the message lists the known ones."""

    def __init__(self, name: str, known: list[str]):
        self.name = name
        self.known = list(known)
        super().__init__(f"unknown robot {name!r}; known robots: {', '.join(self.known)}")


class FrameNotFound(OcpDanceError):
    """A frame named in a robot config does not exist in the model."""

    def __init__(self, config: str, frame: str, available: list[str]):
        shown = ", ".join(available[:40]) + (" ..." if len(available) > 40 else "")
        super().__init__(f"{config}: frame {frame!r} not in the URDF; frames: {shown}")
