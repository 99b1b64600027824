"""Declared physical parameters: dotted name, unit, bounds, documentation."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Parameter:
    """One physical parameter of an arm kind, after SfePy's ``_parameters`` tables.

    Attributes
    ----------
    name
        Dotted name as in shared/formats/measurement.md (``link.EI``).
    unit
        SI unit string (``"N m^2"``).
    doc
        What it is, with its symbol and source.
    default
        Value when the model file does not give it; None means required.
    positive
        True: must be > 0; False: must be >= 0.
    """

    name: str
    unit: str
    doc: str
    default: float | None = None
    positive: bool = True

    def check(self, value: object) -> str | None:
        """Return a fault message for ``value``, or None when it is allowed."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"must be a number [{self.unit}]; got {value!r}"
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            return f"must be finite [{self.unit}]; got {value!r}"
        if self.positive and value <= 0:
            return f"must be > 0 [{self.unit}]; got {value!r}"
        if not self.positive and value < 0:
            return f"must be >= 0 [{self.unit}]; got {value!r}"
        return None
