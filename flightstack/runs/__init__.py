"""Many independent, seeded jobs at once: a process pool on this machine or tasks on a Ray cluster
(:mod:`flightstack.runs.parallel`), and the seed lists the command line takes (:mod:`flightstack.runs.seeds`)."""
