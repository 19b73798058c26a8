"""Errors a bake can end with, each named after the stage that failed.

The command line turns every `BakeError` into one line on stderr and exit code 2;
anything else is a bug in baker.
"""


class BakeError(Exception):
    """A bake that cannot go on, with a message a user can act on."""


class OptionsError(BakeError):
    """An option out of its range, or options that contradict each other."""


class SceneError(BakeError):
    """The asset cannot be read, or holds nothing that can be baked."""


class UnwrapError(BakeError):
    """No lightmap UV layout could be made or used."""


class ExportError(BakeError):
    """An output file could not be written."""


class ClusterError(BakeError):
    """The Dask cluster a batch was sent to cannot be used (not installed, not reachable)."""


class BakeWarning(UserWarning):
    """Something a bake did differently than asked, and went on (the report says it too)."""
