"""The exception tree. Every error a user can cause is a CocontourError whose
message says what went wrong, where, and what to do; the CLI prints it as
`error: <message>` and exits non-zero."""


class CocontourError(Exception):
    """Base of every error the CLI reports without a traceback."""


class InputError(CocontourError):
    """A file or argument is malformed (names the file, line or key)."""


class UnreachableError(CocontourError):
    """A contour point lies outside a robot's reach."""


class InfeasibleError(CocontourError):
    """The planner found no plan within the limits or the search budget."""


class BusError(CocontourError):
    """The CAN bus or a node misbehaved (names the channel or node)."""


class CollisionError(InfeasibleError):
    """A plan brings the two arms' link capsules closer than the minimum clearance."""
