"""`ParamsModel`: the base of every params model (`Params` and its per-stage parts).

Unknown fields are refused (``extra="forbid"``) and an assignment is validated like the
constructor's input, cross-field checks included (``validate_assignment``). Pydantic runs an
"after" model validator on the already-changed object, so a refused assignment would leave the
bad value in place (and the field marked as set); `ParamsModel.__setattr__` puts the previous
value and set-fields back before re-raising.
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
        was_set = set(self.__pydantic_fields_set__)
        try:
            super().__setattr__(name, value)
        except ValidationError:
            if before is not _UNSET:
                self.__dict__[name] = before
            # pydantic marks the field as set before the model check refuses it: put that back
            # too, or an ``exclude_unset`` dump would carry the refused field as the user's
            self.__pydantic_fields_set__.intersection_update(was_set)
            raise
