"""The stream protocol shared by frame sources and pose sources.

A source yields items until ``read()`` returns ``None``; it iterates, and as a context
manager it calls ``close()`` on exit.  :class:`navigation.vision.frames.FrameSource` (stereo
images) and :class:`navigation.tracking.pose_source.PoseSource` (marker poses) are the two kinds.
"""

from __future__ import annotations

import abc
from collections.abc import Iterator
from types import TracebackType
from typing import Generic, TypeVar

Item = TypeVar("Item")
_S = TypeVar("_S", bound="Source")  # the concrete source, for ``with``


class Source(abc.ABC, Generic[Item]):
    """A stream of items; ``read()`` returns ``None`` at the end."""

    @abc.abstractmethod
    def read(self) -> Item | None:
        """The next item, or ``None`` when the source is exhausted."""

    def close(self) -> None:
        """Release the source's resources; calling it twice is harmless."""

    def __iter__(self) -> Iterator[Item]:
        while True:
            item = self.read()
            if item is None:
                return
            yield item

    def __enter__(self: _S) -> _S:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
