"""The shared progress bar of the command-line programs."""

from rich.console import Console

from testbed.terminal import err_console, progress_bar


def _row(bar) -> str:
    out = Console(record=True, width=200)
    out.print(bar.make_tasks_table(bar.tasks))
    return out.export_text()


def test_progress_bar_shows_label_count_texts_in_order():
    bar = progress_bar(
        "[bold]sweep[/] {task.description}", "{task.fields[failed]} failed", count=True
    )
    task = bar.add_task("risk-weight", total=8, completed=3, failed=1)
    row = _row(bar)
    assert row.index("sweep risk-weight") < row.index("3/8") < row.index("1 failed")
    assert bar.live.console is err_console and bar.live.transient
    bar.update(task, completed=8)
    assert "8/8" in _row(bar)


def test_progress_bar_adds_time_columns_only_when_asked():
    plain = progress_bar("drive")
    timed = progress_bar("drive", elapsed=True, remaining=True)
    assert len(timed.columns) == len(plain.columns) + 3  # elapsed, "ETA", time left
    timed.add_task("", total=10, completed=5)
    assert "ETA" in _row(timed)
