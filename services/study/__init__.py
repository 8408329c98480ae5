"""The study runner: the paper's protocol for a participant over zenoh."""
