"""Fault injection: fault plans and the TCP fault proxy (the injector that carries a plan out during a
run is the deployment's: :mod:`comms.deploy.injector`)."""
