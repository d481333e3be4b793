"""`ParamsModel`: the base of every params model (`Params` and its per-stage parts).

Unknown fields are refused (``extra="forbid"``) and an assignment is validated like the
constructor's input, cross-field checks included (``validate_assignment``). Pydantic runs an
"after" model validator on the already-changed object, so a refused assignment would leave the
bad value in place; `ParamsModel.__setattr__` puts the previous value back before re-raising.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

_UNSET = object()


class ParamsModel(BaseModel):
    """Strict, assignment-validated pydantic model (see module doc)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    def __setattr__(self, name: str, value: Any) -> None:
        before = self.__dict__.get(name, _UNSET)
        try:
            super().__setattr__(name, value)
        except ValidationError:
            if before is not _UNSET:
                self.__dict__[name] = before
            raise
