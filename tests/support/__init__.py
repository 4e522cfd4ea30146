"""What every test harness shares: loopback ports (:mod:`support.ports`), the environment and the ending of the
processes a test starts (:mod:`support.processes`), a small real disk (:mod:`support.small_disk`), a bounded Dask
client (:mod:`support.dask_client`), and the rule that marks and checks the tests that start processes
(:mod:`support.tiers`). ``tests/`` is on pytest's ``pythonpath``, so a harness imports ``support.ports``."""
