# The multi-process deployment (router, recorder, world, one service per hub) is filled in with the
# Zenoh transport; until then the system runs in-process: `mrta simulate`.
services: {}
