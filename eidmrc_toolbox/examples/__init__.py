"""Built-in examples: the paper's F-18 scenario."""

from .f18 import F18Scenario, f18

__all__ = ["F18Scenario", "f18"]
