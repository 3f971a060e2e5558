"""Exceptions of the analysis library: each names the bad value and what is allowed."""

from __future__ import annotations


class AnalysisError(ValueError):
    """Base class of every error the analysis library raises on bad input."""


class FilterDesignError(AnalysisError):
    """A low-pass that cannot be built (cutoff at or above Nyquist, bad order, bad rate)."""


class EmptySignalError(AnalysisError):
    """A signal with no samples (or too few for the requested operation)."""


class NonFiniteSampleError(AnalysisError):
    """A NaN or infinite sample handed to a filter that must not absorb it."""


class PeakSettingsError(AnalysisError):
    """Peak-detection settings that are not allowed."""


class BagError(AnalysisError):
    """A rosbag2 bag that cannot be analysed."""


class BagNotFoundError(BagError):
    """The bag path does not exist or is not a rosbag2 bag."""


class MissingTopicError(BagError):
    """The bag lacks topics the analysis needs."""

    def __init__(self, bag: str, missing: list[str], available: list[str]) -> None:
        super().__init__(
            f"bag '{bag}' lacks the topics {missing}; it has {available or 'no topics'}")
        self.bag = bag
        self.missing = missing
        self.available = available


class TruncatedBagError(BagError):
    """A bag whose files are cut short or corrupt (e.g. the recorder was killed)."""


class WrongTypeError(BagError):
    """A topic of the bag has another message type than the analysis reads."""

    def __init__(self, bag: str, topic: str, found: str, expected: str) -> None:
        super().__init__(f"bag '{bag}': topic {topic} has type {found}, expected {expected}")
        self.bag = bag
        self.topic = topic
        self.found = found
        self.expected = expected
