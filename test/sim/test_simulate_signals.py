"""`simulate` stopped by SIGINT: the frame in hand finished, bag and truth closed for the frames made."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

from wavy_triangulation.bag import read_messages

REPO = Path(__file__).resolve().parents[2]
TINY = Path(__file__).with_name('tiny_scenario.yaml')


def test_sigint_closes_a_readable_bag_with_the_truth_of_the_frames_rendered(tmp_path: Path) -> None:
    out = tmp_path / 'tiny'
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    proc = subprocess.Popen([sys.executable, '-m', 'wavy_triangulation.cli', 'simulate', str(TINY), '--frames', '400',
                             '--supersample', '1', '--output', str(out)], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    for line in proc.stderr:  # wait for the first progress line (10 % rendered)
        if line.startswith('simulate ') and '%' in line:
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert 'Traceback' not in err and 'terminate called' not in err
    assert len([line for line in err.splitlines() if 'stopped by SIGINT' in line]) == 1
    counts = Counter(m.topic for m in read_messages(out))
    frames = counts['/stereo/left/image_raw/compressed']
    assert 40 <= frames < 400 and counts['/stereo/right/image_raw/compressed'] == frames
    truth = json.loads((out / 'ground_truth.json').read_text())
    assert truth['frames'] == frames == len(truth['distorted_pixels']) == len(truth['targets'])
