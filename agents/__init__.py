"""The hubs (agents): information sets and the allocation policies (pure logic)."""
