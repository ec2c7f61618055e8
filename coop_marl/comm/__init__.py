"""Communication: what each arm sends its graph neighbours over every link's channel and what
they hold (with its age), when arms send (the protocol), and the reference estimates that travel
in the messages (the observer). ``docs/network.md``."""
