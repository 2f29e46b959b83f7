"""The packaged scenarios (package data, installed as ``ftcf_fmu.scenarios``): read them
with ``ftcf_fmu.load_scenario("ex2_case1")`` or ``ftcf run ex2_case1``; ``ftcf scenarios``
lists them. No code here."""
