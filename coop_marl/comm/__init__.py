"""Communication: what each arm sends its graph neighbours and what they receive (the message
channel, with its delay and noise), and the reference estimates that travel in the messages."""
