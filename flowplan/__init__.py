"""flowplan: variance-adaptive flow-matching motion planner for autonomous driving.

Sub-packages by concern (imports point one way, top to bottom):
``data`` (typed scenarios, WOMD I/O) -> ``viz`` (pictures) -> ``cli`` (commands).
"""

__version__ = "0.1.0"
