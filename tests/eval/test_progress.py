"""eval.progress: progress bars become lines, at most every 10 %, when stderr is not a terminal."""

import io
import re
import subprocess
import sys

from tqdm import tqdm

from eval.progress import LineProgressStream, lines_when_piped, progress_bar


def test_a_bar_written_to_a_file_is_lines_at_most_every_ten_percent_and_at_its_end():
    out = io.StringIO()
    stream = LineProgressStream(out)
    for _ in tqdm(range(1000), desc="render", unit="frame", file=stream, mininterval=0):
        pass
    text = out.getvalue()
    assert "\r" not in text
    rows = text.splitlines()
    assert 2 <= len(rows) <= 10
    percents = [int(re.search(r"(\d+)%", r).group(1)) for r in rows]
    assert percents == sorted(percents) and percents[-1] == 100
    assert all(r.startswith("render: ") for r in rows)
    steps = [p // 10 for p in percents[:-1]]
    assert len(steps) == len(set(steps))                   # one line per 10 % at most


def test_text_that_is_not_a_bar_passes_through_unchanged():
    out = io.StringIO()
    stream = LineProgressStream(out)
    stream.write("p3p run: error: something\n")
    stream.write("partial ")
    stream.write("line\n")
    assert out.getvalue() == "p3p run: error: something\npartial line\n"


def test_two_stages_each_write_their_own_lines():
    out = io.StringIO()
    stream = LineProgressStream(out)
    for desc in ("detect", "track"):
        for _ in tqdm(range(50), desc=desc, file=stream, mininterval=0):
            pass
    rows = out.getvalue().splitlines()
    assert {r.split(":")[0] for r in rows} == {"detect", "track"}
    assert rows[-1].startswith("track: 100%")


def test_a_bar_without_a_total_writes_only_its_end():
    out = io.StringIO()
    for _ in tqdm(iter(range(300)), desc="render", file=LineProgressStream(out), mininterval=0):
        pass
    rows = out.getvalue().splitlines()
    assert len(rows) == 1 and "300" in rows[0]


def test_progress_bar_of_the_eval_stages_writes_lines_to_a_pipe():
    code = ("from eval.progress import progress_bar\n"
            "with progress_bar(200, 'log', 'frame') as bar:\n"
            "    for _ in range(200): bar.update(1)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert "\r" not in done.stderr and done.stderr.splitlines()[-1].startswith("log: 100%")


def test_p3p_wraps_stderr_only_while_it_is_not_a_terminal(monkeypatch):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    with lines_when_piped():
        assert sys.stderr is term
    pipe = io.StringIO()
    monkeypatch.setattr(sys, "stderr", pipe)
    with lines_when_piped():
        assert isinstance(sys.stderr, LineProgressStream)
    assert sys.stderr is pipe


def test_a_disabled_bar_writes_nothing(capsys):
    with progress_bar(10, "log", "frame", enabled=False) as bar:
        bar.update(10)
    assert capsys.readouterr().err == ""
