"""One arm, several programs on one computer: live state in shared memory.

:mod:`.segment` is the block of shared memory and its seqlock, :mod:`.writer`
the one-writer token, :mod:`.host` the process that owns the arm
(:class:`~umirobot_edu.arms.shared.host.SharedArmHost`) and the programs that attach to it
(:class:`~umirobot_edu.arms.shared.host.SharedArm`).

Nothing is imported here, so importing one module of the family costs only that module.
"""
