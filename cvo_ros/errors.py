"""Errors raised by the cvo_ros library.

Library code raises these (chained with ``raise ... from err``); only the ``cvo`` command and
each node's ``main()`` turn them into exit codes and log lines.
"""


class CvoError(Exception):
    """Base class of every error cvo_ros raises on purpose."""


class BagError(CvoError):
    """A bag cannot be read or written: missing, malformed, truncated, wrong type."""


class MessageError(BagError):
    """One message cannot be converted: unknown encoding, size mismatch, bad values.

    ``topic`` and ``stamp`` (nanoseconds) name the message when they are known.
    """

    def __init__(self, message: str, *, topic: str | None = None, stamp: int | None = None):
        self.topic = topic
        self.stamp = stamp
        self.reason = message  # the message without the location, to re-raise with a better one
        where = ", ".join(p for p in (topic and f"topic {topic}", stamp is not None and f"stamp {stamp}") if p)
        super().__init__(f"{message} ({where})" if where else message)


class DatasetError(CvoError):
    """A data set folder or its dataset.yaml is missing or inconsistent."""


class ConfigError(CvoError):
    """A configuration file or value is invalid."""


class CheckpointError(CvoError):
    """A checkpoint is missing, unreadable, or does not fit the requested use."""


class Cancelled(CvoError):
    """Work stopped on its owner's request (a node shutting down); none of its results were kept."""


class SimError(CvoError):
    """The simulator cannot build, render or move in an apartment."""
