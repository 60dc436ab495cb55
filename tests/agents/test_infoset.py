"""The information set's arrays: the paths for a few packages (numbers one by one) and for many (one
numpy call) give the same bits, so which one runs never changes an outcome."""

import numpy as np
import pytest

from agents import setup
from agents.infoset import Columns, Packages, TaskBook
from agents.registry import load_config
from world.travel import Spread


def _books(depots: int, drones: int, trial: int) -> list[TaskBook]:
    """Every hub's book with the packages it senses in one trial, all known at once."""
    config = load_config(depots=depots, drones=drones)
    scenario = setup.scenario(config)
    world = setup.world(config, trial)
    books = []
    for h in range(scenario.n_hubs):
        book = TaskBook(scenario, Spread.STD)
        book.add([k for k in world.tasks if world.visible[k.id, h]])
        books.append(book)
    return books


@pytest.mark.parametrize("depots, drones, trial", [(5, 15, 0), (5, 15, 1), (10, 100, 0)])
def test_columns_one_by_one_are_the_columns_of_the_matrix(depots, drones, trial):
    compared = by_lists = sensed = 0
    for book in _books(depots, drones, trial):
        for t in (0, 20, 60, 95):
            if not book.available(t):
                continue
            cols = book.columns(t)
            alone = Packages(cols.ids, cols.packages.rows, depots)  # no matrix read from it
            for h in range(depots):
                for n in (1, 3):
                    assert alone.travel(h, n).tobytes() == np.repeat(cols.mu[None, :, h], n, 0).tobytes()
            matrix = Columns(cols.now, cols.packages)
            assert matrix.p.shape == (len(cols.ids), depots)  # every column at once: the array path below
            hubs = list(range(depots))
            for h in hubs:
                assert cols.p_of(h).tobytes() == matrix.p_of(h).tobytes()
                lists = Columns(cols.now, cols.packages)  # a small turn's rows, one by one
                by_lists += len(cols.ids) <= 24
                assert np.array(lists.p_list(h)).tobytes() == matrix.p[:, h].tobytes()
                weighed = matrix.p[:, h] * matrix.in_range[:, h]
                assert np.array(lists.weighed_list(h), dtype=float).tobytes() == weighed.tobytes()
                peer = Columns(cols.now, cols.packages)  # a peer's row alone: only what it senses is weighed
                assert np.array(peer.weighed_list(h), dtype=float).tobytes() == weighed.tobytes()
                sensed += 0 < matrix.in_range[:, h].sum() < len(cols.ids)
            for peers in ([0], [1, 1, 2], [2, 0, 2]):  # a drone per entry: its hub's row
                if len(set(peers)) * len(cols.ids) <= 24:
                    compared += 1
                fresh = Columns(cols.now, cols.packages)
                assert fresh.weighed(peers).tobytes() == np.ascontiguousarray(matrix.weighed(peers)).tobytes()
    assert compared > 5  # the one-by-one path of weighed ran
    assert by_lists > 5  # and that of the lists
    assert sensed > 5  # with packages a hub does not sense beside some it does


def test_travel_rows_made_at_once_are_those_made_one_by_one():
    """What lets the in-process runner make an episode's rows in one call (comms.local.Episode.hubs)."""
    config = load_config()
    scenario = setup.scenario(config)
    for trial in range(5):
        locations = [(k.lat, k.lon, k.cell) for k in setup.world(config, trial).tasks]
        scenario._rows.clear()
        at_once = scenario.travel_rows(locations, config.planner)
        scenario._rows.clear()
        one_by_one = [scenario.travel_rows([loc], config.planner)[0] for loc in locations]
        assert repr(at_once) == repr(one_by_one)
    scenario._rows.clear()


def test_a_book_makes_the_rows_it_misses_as_the_scenario_makes_them(monkeypatch):
    """TaskBook.add reads a package's row in the scenario's table, and makes those of a whole report at
    once when one is missing (a hub process, whose rows nobody made before): the same rows either way."""
    from world.scenario import Scenario

    config = load_config()
    scenario = setup.scenario(config)
    world = setup.world(config, 2)
    made = []
    travel_rows = Scenario.travel_rows
    monkeypatch.setattr(Scenario, "travel_rows", lambda s, locations, spread: (made.append(len(locations)),
                                                                               travel_rows(s, locations, spread))[1])
    books = {}
    for when in ("cold", "warm"):
        if when == "cold":
            scenario._rows.clear()
        made.clear()
        books[when] = [TaskBook(scenario, config.planner) for _ in range(scenario.n_hubs)]
        for t in range(config.horizon):  # as the reports bring them: a tick's packages together
            for h, book in enumerate(books[when]):
                book.add(tuple(k for k in world.tasks if k.reveal == t and world.visible[k.id, h]))
        assert (sum(made) > 0) == (when == "cold")
    scenario._rows.clear()
    for cold, warm in zip(books["cold"], books["warm"]):
        assert cold._rows.keys() == warm._rows.keys() and len(cold._rows) > 5
        expected = scenario.travel_rows([(world.tasks[k].lat, world.tasks[k].lon, world.tasks[k].cell)
                                         for k in cold._rows], config.planner)
        assert repr(list(cold._rows.values())) == repr(list(warm._rows.values()))
        assert repr([row[2:] for row in cold._rows.values()]) == repr(expected)
    scenario._rows.clear()


def test_a_row_one_by_one_is_prepared_success_at_the_edges():
    """p_list's operations in line are prepared_success's: the same bits where the clip binds, at its
    ends exactly, for an unreachable hub (mu inf) and a zero-width distribution (mu 0)."""
    from world.travel import prepared_success

    mus = [0.0, 3.0, np.inf, 7.5, 2.0]
    invs = [1e300, 0.5, 1.0, 1 / 3, 0.25]
    deadlines = [0.0, 1.0, 2.5, 4.0, 6.0, 9.0, 12.5, 30.0]
    rows = [(0.0, d, tuple(mus), tuple(invs), (True,) * 5) for d in deadlines]
    packages = Packages(list(range(len(rows))), rows, 5)
    for now in (0, 1, 2, 5):
        for h in range(5):
            got = Columns(now, packages).p_list(h)
            assert np.array(got).tobytes() == np.array([prepared_success(d - now, mus[h], invs[h]) for d in deadlines]).tobytes()
    assert {0.0, 1.0} <= set(Columns(0, packages).p_list(1) + Columns(5, packages).p_list(1))  # both clips bound


def test_the_book_keeps_its_packages_in_order_and_a_given_table_unchanged():
    """Packages coming, attempted and expiring in any order: each step's table is the known packages by
    number with their rows and deadlines, and a table handed out before stays as it was."""
    config = load_config()
    scenario = setup.scenario(config)
    tasks = setup.world(config, 3).tasks
    rng = np.random.default_rng(8)
    book = TaskBook(scenario, Spread.STD)
    given = []
    for t in range(0, 160, 2):
        book.add([tasks[i] for i in rng.choice(len(tasks), int(rng.integers(0, 4)), replace=False)])
        if rng.random() < 0.5:
            book.mark_attempted(rng.choice(len(tasks), 2, replace=False).tolist())
        if book.available(t):
            packages = book.columns(t).packages
            assert packages.ids == sorted(book._rows)
            assert packages.rows == [book._rows[k] for k in packages.ids]
            assert packages.deadline_list == [row[1] for row in packages.rows]
            given.append((packages, list(packages.ids), list(packages.rows), list(packages.deadline_list)))
    assert len(given) > 30
    for packages, ids, rows, deadlines in given:
        assert (packages.ids, packages.rows, packages.deadline_list) == (ids, rows, deadlines)
