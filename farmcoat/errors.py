"""The one exception type for bad input.

Every problem a user can cause (a bad job file, mesh, template, key or argument) is raised as a
:class:`FarmcoatError` whose message is one line naming the file, the field (and YAML line where
known) and what is wrong. The CLI prints that line and exits with code 2; nothing else is shown.
"""


class FarmcoatError(ValueError):
    """Bad input: the message is a single line meant for the user."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))
