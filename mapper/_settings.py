"""What the mapper reads from the environment: one settings object, read once per process.

``mapper_settings()`` parses the environment the first time it is called and returns the same frozen
``MapperSettings`` afterwards; no other module of the mapper reads ``os.environ`` (the segmenter
process hands it on to its child unchanged). Tests and embedders build their own with
``MapperSettings.from_env({...})`` or the constructor.

- ``COGREAL_MODEL_DIR``: where installed model weights live (the learned segmenter's detectors).
- ``COGREAL_BACKGROUND_NICE``: the nice increment of background threads (0-19; 0 disables).
- ``XDG_DATA_HOME`` (Linux), ``LOCALAPPDATA`` (Windows): the per-user data directory.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Mapping
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from ._errors import ConfigError

DEFAULT_NICE = 10


def _checkout() -> Path | None:
    """The source checkout this package runs from (an editable install or PYTHONPATH), or None (a
    wheel install: the folder above the package is site-packages, with no project file)."""
    root = Path(__file__).resolve().parents[1]
    try:
        project = (root / "pyproject.toml").read_text()
    except OSError:
        return None
    return root if 'name = "cognitivereality"' in project else None


CHECKOUT = _checkout()


def platform_data_dir(env: Mapping[str, str], home: Path) -> Path:
    """The per-user data directory of this platform, ``cogreal`` under it."""
    if sys.platform == "win32":
        base = Path(env["LOCALAPPDATA"]) if env.get("LOCALAPPDATA") else home / "AppData" / "Local"
    elif sys.platform == "darwin":
        base = home / "Library" / "Application Support"
    else:
        base = Path(env["XDG_DATA_HOME"]) if env.get("XDG_DATA_HOME") else home / ".local" / "share"
    return base / "cogreal"


class MapperSettings(BaseModel):
    """The mapper's environment, parsed."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    model_dir: Path | None = Field(default=None, description="COGREAL_MODEL_DIR; None = the default below")
    data_dir: Path = Field(description="the platform's per-user data directory for cogreal")
    checkout: Path | None = Field(default=CHECKOUT, description="the source checkout, if running from one")
    background_nice: int = Field(
        default=DEFAULT_NICE,
        ge=0,
        le=19,
        description="COGREAL_BACKGROUND_NICE: nice steps for background threads",
    )

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> MapperSettings:
        """Parse ``env`` (the process environment when None); ``ConfigError`` names a bad variable."""
        e = os.environ if env is None else env
        nice = DEFAULT_NICE
        raw = e.get("COGREAL_BACKGROUND_NICE", "").strip()
        if raw:
            try:
                nice = int(raw)
            except ValueError:
                raise ConfigError("COGREAL_BACKGROUND_NICE", f"not an integer: {raw!r}") from None
            if not 0 <= nice <= 19:
                raise ConfigError("COGREAL_BACKGROUND_NICE", f"must be in [0, 19], got {nice}")
        model_dir = e.get("COGREAL_MODEL_DIR", "").strip()
        return cls(
            model_dir=Path(model_dir) if model_dir else None,
            data_dir=platform_data_dir(e, Path.home()),
            background_nice=nice,
        )

    @property
    def models_root(self) -> Path:
        """Where model weights are installed and read: ``COGREAL_MODEL_DIR`` when set; else, running
        from a source checkout, its ``var/models`` (what ``make setup`` fills); else
        ``<platform data dir>/models`` (a wheel install)."""
        if self.model_dir is not None:
            return self.model_dir
        if self.checkout is not None:
            return self.checkout / "var" / "models"
        return self.data_dir / "models"


@functools.cache
def mapper_settings() -> MapperSettings:
    """The process's settings, read from the environment on first use."""
    return MapperSettings.from_env()
