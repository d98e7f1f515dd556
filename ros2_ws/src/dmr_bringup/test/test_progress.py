"""Progress output: a redrawn bar on a real terminal (a pty), plain lines every ~10 % elsewhere."""

import io
import os
import tty

from dmr_bringup.progress import Progress


def test_off_a_terminal_a_plain_line_every_tenth():
    out = io.StringIO()
    bar = Progress(135, stream=out)
    for i in range(1, 136):
        bar.update(i)
    bar.close()
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    percents = [int(line.split("(")[1].split(" ")[0]) for line in lines]
    assert len(lines) == 10 and lines[-1].startswith("135/135 runs (100 %)")
    assert percents[0] == 10 and all(9 <= b - a <= 11 for a, b in zip(percents, percents[1:]))


def test_on_a_terminal_the_bar_is_redrawn_in_place():
    master, slave = os.openpty()
    tty.setraw(slave)  # no newline translation: the bytes as written
    with open(slave, "w") as terminal:
        bar = Progress(20, stream=terminal)
        for i in range(1, 21):
            bar.update(i)
        bar.close()
    chunks = []
    while True:  # everything written, however the pty splits it; EIO once the slave side is closed
        try:
            chunk = os.read(master, 65536)
        except OSError:
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(master)
    text = b"".join(chunks).decode()
    assert text.count("\r") == 20 and text.count("\n") == 1
    assert text.rsplit("\r", 1)[1].startswith("[" + "#" * 30 + "] 20/20 runs")
