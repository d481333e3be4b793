"""Named parameter presets: create / replace / delete, and the bundled profiles offered as presets.
"""

from __future__ import annotations

import json
import re
from typing import Any

from app.schemas import PresetOut
from app.services.core import ServicesCore
from app.services.errors import BadInput
from app.services.params import check_api_params
from pipeline.config import Params

PRESET_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9 _.\-]{0,63}$")


class PresetsMixin(ServicesCore):
    """Named presets (stored in the database) and the bundled profile presets."""

    def _preset_out(self, row: Any) -> PresetOut:
        return PresetOut(
            name=row["name"], params=json.loads(row["params"]),
            created_at=row["created_at"], updated_at=row["updated_at"],
        )

    def list_presets(self) -> list[PresetOut]:
        return [self._preset_out(r) for r in self.store.preset_rows()]

    def get_preset(self, name: str) -> PresetOut:
        return self._preset_out(self.store.preset_row(name))

    def put_preset(self, name: str, params: Params) -> PresetOut:
        """Create or replace a named preset (names: letters, digits, space _ . -; <= 64)."""
        if not PRESET_NAME_RE.match(name):
            raise BadInput(f"preset name {name!r}: use 1-64 letters, digits, space, _ . - (starting with a letter or digit)")
        check_api_params(params)
        self.store.put_preset(name, params.model_dump_json())
        self.bus.emit("preset_changed", name=name, deleted=False)
        return self.get_preset(name)

    def delete_preset(self, name: str) -> None:
        self.store.delete_preset(name)
        self.bus.emit("preset_changed", name=name, deleted=True)

    def register_profile_presets(self) -> list[str]:
        """Offer each bundled parameter profile (``pipeline/profiles/*.json``, e.g. the tuned
        tracking profile) as a preset of the same name, once (remembered, so a deleted or
        edited preset is left alone). Returns the names added."""
        from pipeline.detect.profiles import list_profiles, load_profile

        added: list[str] = []
        for name in list_profiles():
            key = f"profile-preset:{name}"
            if self.store.get_meta(key) is not None:
                continue
            self.store.put_preset(name, load_profile(name).model_dump_json())
            self.store.set_meta(key, name)
            self.bus.emit("preset_changed", name=name, deleted=False)
            added.append(name)
        return added
