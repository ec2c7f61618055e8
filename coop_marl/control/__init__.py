"""Control: the QP terms (one module each), the solver layer, one arm's QP controller, the
safety projection, and the hand-written policies built on them."""
