"""batwing-run's results without a graph: the summary document, a missing or unclosed bag."""

from __future__ import annotations

from pathlib import Path

from batwing_bringup.graph import Child, NodeSpec
from batwing_bringup.job_plan import parse_args
from batwing_bringup.job_report import bag_and_report, run_doc


def _doc(tmp_path: Path) -> dict:
    child = Child(NodeSpec('batwing_sim', 'sim_node', 'sim_node'), ['x'], tmp_path / 'sim.log',
                  returncode=0)
    return run_doc(tmp_path, parse_args(['--domain', '7', '--no-report']), [child],
                   duration_s=15.0, ran_s=15.0123, stop_s=0.456, stopped_by='', notes=[])


def test_the_summary_document_holds_the_run_and_each_node(tmp_path):
    doc = _doc(tmp_path)
    assert doc == {'run_dir': str(tmp_path), 'duration_s': 15.0, 'ran_s': 15.01,
                   'stop_s': 0.46, 'port': '', 'domain_id': 7, 'stopped_by': '', 'notes': [],
                   'nodes': [{'name': 'sim_node', 'returncode': 0, 'killed': False,
                              'log': str(tmp_path / 'sim.log')}]}


def test_no_bag_is_one_problem_and_no_report(tmp_path):
    doc, problems = _doc(tmp_path), []
    bag_and_report(tmp_path, parse_args(['--domain', '7']), {}, doc, problems, True)
    assert problems == [f'no bag at {tmp_path / "bag"}'] and 'report' not in doc


def test_a_bag_folder_without_metadata_is_recovered_or_said_not_recoverable(tmp_path):
    (tmp_path / 'bag').mkdir()
    doc, problems = _doc(tmp_path), []
    bag_and_report(tmp_path, parse_args(['--domain', '7']), {}, doc, problems, True)
    assert problems[0].startswith('bag not recoverable: ')
    assert problems[1] == f'no bag at {tmp_path / "bag"}'


def test_the_help_line_is_the_main_jobs_first_docstring_line():
    from batwing_bringup import job_plan, main_job
    assert job_plan.DESCRIPTION == main_job.__doc__.splitlines()[0]
