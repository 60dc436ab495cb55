from pathlib import Path

ROOT = Path(__file__).parents[1]


def test_ci_runs_exactly_the_readme_test_command():
    lines = ROOT.joinpath("README.md").read_text().split("```sh\n", 1)[1].split("```", 1)[0].splitlines()
    main, tests = lines
    assert "pytest" in tests and "mrta" in main
    assert tests in ROOT.joinpath(".ci/run").read_text().splitlines()
