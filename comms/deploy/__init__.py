"""A local deployment of ``mrta run``: the roles as commands, forked from a role server, started,
watched and stopped together, and the fault injector that acts on them."""
