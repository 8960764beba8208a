"""Pure control equations: UFIC (3)-(6), BO references, blending (14)-(20), tank (25)-(27), PQMs (7)-(9).

Nothing in here reads or writes the simulator: every function takes a read-only snapshot
and typed parameters and returns a value.
"""
