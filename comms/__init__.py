"""Communication: graphs, the turn protocol, messages and their transports."""
