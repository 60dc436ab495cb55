"""The world: the San Francisco delivery scenario, its physics and the task stream (pure logic)."""
