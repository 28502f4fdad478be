"""The two exception types farmcoat raises on purpose: bad input, and a failed environment.

Every problem a user can cause (a bad job file, mesh, template, key or argument) is raised as a
:class:`FarmcoatError` whose message is one line naming the file, the field (and YAML line where
known) and what is wrong. The CLI prints that line and exits with code 2; nothing else is shown.
The same input fails the same way again, so the farm never retries it.

What the environment does to a correct job (a renderer that times out or crashes, a broker that is
unreachable, a disk that is full) is an :class:`EnvironmentFailure`: also one line, exit code 1,
and the farm retries the frame with back-off, since another attempt (or another machine) may pass.
"""


def _one_line(message: object) -> str:
    return " ".join(str(message).split())


class FarmcoatError(ValueError):
    """Bad input: the message is a single line meant for the user. Never retried."""

    def __init__(self, message: str):
        super().__init__(_one_line(message))


class EnvironmentFailure(RuntimeError):
    """The environment failed, not the input (renderer, broker, disk): one line, retried, exit 1."""

    def __init__(self, message: str):
        super().__init__(_one_line(message))
