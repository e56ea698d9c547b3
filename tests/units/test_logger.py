"""Console table alignment and progress.csv rows."""
import csv
import io

from experiments.runs.logger import CONSOLE_COLUMNS, PROGRESS_COLUMNS, ConsolePrinter, ProgressCsv


def row(epoch, ret):
    values = {c: 0.0 for c in PROGRESS_COLUMNS}
    values.update(epoch=epoch, env_steps=5000 * (epoch + 1), trajectories=250, return_mean=ret, return_min=ret,
                  return_max=ret, length_mean=ret, loss=-123.456, entropy=0.69, seconds=1.5)
    return values


def test_console_rows_align_with_the_header():
    out = io.StringIO()
    printer = ConsolePrinter(total_epochs=3, stream=out, progress_bar=False)
    for epoch, ret in enumerate([9.0, 123.4, 200.0]):
        printer(row(epoch, ret))
    lines = out.getvalue().splitlines()
    assert len(lines) == 5
    header = lines[0]
    for line in lines[2:]:
        assert len(line) == len(header)
    for key, head, _, _ in CONSOLE_COLUMNS:
        assert head in header
    # Columns end at the same place in every row: right-aligned values under right-aligned headers.
    assert lines[2].rstrip().endswith("1.5") and lines[4].split()[3] == "200.0"


def test_progress_csv_appends_complete_rows(tmp_path):
    path = tmp_path / "progress.csv"
    writer = ProgressCsv(str(path))
    writer(row(0, 10.0))
    writer.close()
    writer = ProgressCsv(str(path))  # reopening appends, no second header
    writer(row(1, 20.0))
    writer.close()
    rows = list(csv.DictReader(path.open()))
    assert [r["epoch"] for r in rows] == ["0", "1"]
    assert float(rows[1]["return_mean"]) == 20.0
    assert list(rows[0]) == list(PROGRESS_COLUMNS)
