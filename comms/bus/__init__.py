"""The Zenoh transport: strict wire models and keys, the ACL, the sessions and the nodes (router, world,
hubs, fleet planner, watcher); ``mrta run``'s deployment of them is :mod:`comms.deploy`."""
