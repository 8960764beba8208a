"""What a worker is handed and hands back: one run of a campaign or a recording.

Plain data (pickled to the workers), apart from both the planners (:mod:`~blendctl.experiments.campaign`,
:mod:`~blendctl.experiments.record`) and the backends that execute it
(:mod:`~blendctl.experiments.backends`), so that none of them imports another for these types.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class RunTask:
    """One run, as a worker gets it (plain data: it is pickled to the worker)."""

    variant: str
    position: str
    method: str
    seed: int
    recipe_text: str
    """The recipe YAML with the overrides applied (what the log records)."""
    source: str
    models_dir: str | None
    metadata: dict[str, str] = field(default_factory=dict)
    """Campaign entries added to the log's metadata (campaign id, overrides)."""

    @property
    def stem(self) -> str:
        """File name of the run without suffix, unique within the variant's folder."""
        return f"{self.position}-{self.method}-s{self.seed}"


@dataclass(frozen=True)
class RunOutput:
    """What a worker hands back: the trial's result and its whole log file."""

    result: dict[str, Any]
    log_bytes: bytes
