"""Learning: the wrappers that put a policy's action through the QP's constraints (residual and
safety), the training env factories, and the checkpoints of learned policies."""
