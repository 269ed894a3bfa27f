"""The MQTT outbox's file on its own: what it holds survives closing it (and a process killed
while it writes), sequence numbers never go back or repeat, a full outbox refuses and counts."""

from __future__ import annotations

import subprocess
import sys
import threading

from app.service.mqtt.outbox import Outbox


def test_what_waits_survives_a_reopen_and_seq_never_repeats(tmp_path):
    box = Outbox(tmp_path / "o.db", 100)
    seqs = [box.put(f"c:{i}", "t", f"{i}".encode()) for i in range(5)]
    assert seqs == sorted(seqs) and len(set(seqs)) == 5
    box.remove(seqs[0])
    box.close()
    box = Outbox(tmp_path / "o.db", 100)
    assert len(box) == 4 and box.head().key == "c:1" and box.head().body == b"1"
    assert box.oldest_at is not None
    for s in seqs[1:]:
        box.remove(s)
    assert len(box) == 0 and box.head() is None and box.oldest_at is None
    assert box.put("c:5", "t", b"5") > seqs[-1]  # after emptying: still higher
    box.close()


def test_a_full_outbox_refuses_counts_and_remembers(tmp_path):
    box = Outbox(tmp_path / "o.db", 10)
    assert all(box.put(f"c:{i}", "t", b"x") for i in range(10))
    assert box.full and box.put("c:10", "t", b"x") is None and box.put("c:11", "t", b"x") is None
    assert len(box) == 10 and box.refused == 2
    box.remove(box.head().seq)
    assert not box.full and box.put("c:12", "t", b"x") is not None
    box.close()
    again = Outbox(tmp_path / "o.db", 10)
    assert again.refused_total == 2 and again.refused == 0 and len(again) == 10
    again.close()


def test_concurrent_writers_get_distinct_increasing_seqs(tmp_path):
    box = Outbox(tmp_path / "o.db", 10_000)
    got: list[int] = []
    lock = threading.Lock()

    def write(k):
        for i in range(50):
            s = box.put(f"c:{k}-{i}", "t", b"x")
            with lock:
                got.append(s)

    threads = [threading.Thread(target=write, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == len(set(got)) == 200 == len(box)
    box.close()


def test_a_put_that_returned_survives_the_process_being_killed(tmp_path):
    """A child queues messages and prints each seq once put() returns; it is SIGKILLed
    mid-stream; every seq it printed is in the file."""
    code = (
        "import sys\n"
        "from app.service.mqtt.outbox import Outbox\n"
        f"box = Outbox({str(tmp_path / 'o.db')!r}, 10**6)\n"
        "i = 0\n"
        "while True:\n"
        "    print(box.put(f'c:{i}', 't', b'x' * 200), flush=True)\n"
        "    i += 1\n"
    )
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    printed = [int(child.stdout.readline()) for _ in range(100)]
    child.kill()
    child.wait(10)
    box = Outbox(tmp_path / "o.db", 10**6)
    held = set()
    while (head := box.head()) is not None:
        held.add(head.seq)
        box.remove(head.seq)
    assert set(printed) <= held
    box.close()


def test_the_ledger_knows_what_a_session_queued_until_the_next_one(tmp_path):
    box = Outbox(tmp_path / "o.db", 100)
    assert box.session is None
    box.serve(7)
    box.put("c:1", "t", b"x", session=7, attempt=1)
    box.put("c:2", "t", b"x", session=7, attempt=2)
    box.put("c:3", "t", b"x")  # no attempt: not in the ledger
    box.remove(box.head().seq)  # sent: still known as queued
    box.close()
    box = Outbox(tmp_path / "o.db", 100)
    assert box.session == 7 and box.queued_attempts(7) == {1, 2} and box.queued_attempts(8) == set()
    box.serve(8)
    assert box.session == 8 and box.queued_attempts(7) == set() and len(box) == 2
    box.close()
