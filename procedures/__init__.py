"""Task sequences (procedures): data files, a validating loader and a runner written against the bus
contract only (ARCHITECTURE.md: procedures drive the robot exactly as an operator or a script does)."""

from procedures.model import EMove, Procedure, ProcedureError, Step, load, load_library
from procedures.runner import Runner, Status

__all__ = ["EMove", "Procedure", "ProcedureError", "Runner", "Status", "Step", "load", "load_library"]
