"""Errors of `Services`: `NotFound` (404), `Conflict` (409), `BadInput` (422), `TooLarge`
(413), `ParamsInvalid` (422 with field paths), `LiveUnavailable`.
"""

from __future__ import annotations

from typing import Any

from app.store import Conflict, NotFound

__all__ = ['BadInput', 'Conflict', 'LiveUnavailable', 'NotFound', 'ParamsInvalid', 'TooLarge']

class BadInput(ValueError):
    """Input that cannot be used; the message names the file / field and the problem (422)."""


class LiveUnavailable(RuntimeError):
    """The live pipeline of a session could not be built (frames are still stored)."""


class TooLarge(BadInput):
    """Input above a configured limit; the message names the limit setting (413)."""


class ParamsInvalid(ValueError):
    """Invalid params; ``errors`` is a list of {field, msg, type} with dotted field paths."""

    def __init__(self, errors: list[dict[str, Any]]):
        self.errors = errors
        super().__init__("; ".join(f"{e['field']}: {e['msg']}" for e in errors))


