"""habitat_sim.utils of the test double."""
