"""The shipped cpu-small models, as package data (``flowplan checkpoint list`` names them).

Addressed by name wherever a checkpoint is asked for (``--checkpoint cpu-small``);
:func:`flowplan.checkpoint.resolve` maps a name to its file here, so they work
from a regular (non-editable) install too.
"""
