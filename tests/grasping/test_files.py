"""grasping.files: a file another process reads is whole whenever it reads it."""

import json
import threading

from grasping.files import write_atomically


def test_a_reader_never_sees_a_partial_file_while_it_is_rewritten(tmp_path):
    path = tmp_path / "dataset.json"
    write_atomically(path, json.dumps({"n": 0}))
    seen, stop = [], threading.Event()

    def read():
        while not stop.is_set():
            seen.append(path.read_text())

    reader = threading.Thread(target=read)
    reader.start()
    try:
        for n in range(1, 300):
            write_atomically(path, json.dumps({"n": n, "pad": "x" * 20000}, indent=1))
    finally:
        stop.set()
        reader.join()
    assert seen and all(json.loads(text)["n"] >= 0 for text in seen)  # each read parses: never empty or cut
    assert json.loads(path.read_text())["n"] == 299
    assert [p.name for p in tmp_path.iterdir()] == ["dataset.json"]  # no temporary file left behind
