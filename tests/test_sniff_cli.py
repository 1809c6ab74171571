"""`cosim sniff`: CSV on stdout, per-MAC summary on stderr, --json, errors exit 2."""

from __future__ import annotations

import json
from pathlib import Path

from cosim.app.cli import main

FIX = Path(__file__).parent / "fixtures"

CSV = """t_s,mac,rssi_dbm,seq,channel
1000.000001,aa:bb:cc:00:00:01,-40,100,6
1000.500000,aa:bb:cc:00:00:01,-55,101,6
1001.250000,02:11:22:33:44:02,-80,7,6
1002.000000,02:11:22:33:44:02,-90,8,6
1003.750000,aa:bb:cc:00:00:01,-19,4095,6
"""


def test_csv_on_stdout_and_summary_on_stderr(capsys):
    assert main(["sniff", str(FIX / "probes_le_fcs.pcap")]) == 0
    out, err = capsys.readouterr()
    assert out == CSV
    assert "8 frames, 5 probe requests from 2 sources" in err
    assert "aa:bb:cc:00:00:01" in err and "-19" in err and "control 1" in err


def test_json_summary(capsys):
    assert main(["sniff", "--json", str(FIX / "probes_be_tsresol9.pcapng")]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {k: doc[k] for k in ("frames", "probe_requests", "distinct_sources", "rssi_min_dbm", "rssi_max_dbm", "skipped")} == {
        "frames": 8, "probe_requests": 5, "distinct_sources": 2, "rssi_min_dbm": -90, "rssi_max_dbm": -19,
        "skipped": {"control": 1, "data": 1, "other_management": 1},
    }
    assert doc["sources"]["aa:bb:cc:00:00:01"]["frames"] == 3


def test_deny_list(capsys):
    assert main(["sniff", "--json", "--deny", "aa:bb:cc:00:00:01", str(FIX / "probes_le_fcs.pcap")]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["probe_requests"] == 2 and doc["skipped"]["denied_mac"] == 3


def test_truncated_file_prints_earlier_rows_then_exits_2(capsys):
    assert main(["sniff", str(FIX / "truncated.pcap")]) == 2
    out, err = capsys.readouterr()
    assert out == "".join(CSV.splitlines(keepends=True)[:4])
    assert "cosim sniff: error:" in err and "truncated at byte" in err and "Traceback" not in err


def test_bad_inputs_exit_2_with_one_message(capsys, tmp_path):
    for path, msg in [(FIX / "not_a_capture.txt", "not a pcap or pcapng capture"),
                      (FIX / "ethernet.pcap", "not 127 (802.11 + radiotap)"),
                      (tmp_path / "nope.pcap", "cannot open capture")]:
        assert main(["sniff", str(path)]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("error:") == 1
    assert main(["sniff", "--allow", "zz", str(FIX / "probes_le_fcs.pcap")]) == 2
    assert "'zz' is not a MAC" in capsys.readouterr().err
