"""What a batch did, for people: each bag's ``report.md``, its ``batch.json`` (what a re-run reads to skip
it), and the table over all bags (``summary.md``, also printed).

A bag's **throughput** is its frames over the seconds its tasks took (the chunks' times added: what one
worker would take for it); the batch's is every frame replayed over the batch's wall time.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

STATE_FILE, REPORT_FILE, SUMMARY_FILE = 'batch.json', 'report.md', 'summary.md'
DONE, FAILED, SKIPPED = 'done', 'failed', 'skipped'


@dataclass
class BagOutcome:
    """One bag of the batch: ``status`` (done, failed, skipped: done by an earlier run with the same
    content key), frames replayed and estimates published, the tasks' seconds, chunks and the landmarks
    re-found at each chunk boundary (under new ids), problems (kind -> count, first line), ``reason`` when failed (one
    line), ``output`` the output bag."""

    name: str
    bag: str
    key: str
    status: str
    frames: int = 0
    published_frames: int = 0
    estimates: int = 0
    seconds: float = 0.0
    chunks: int = 1
    continued: list[int] = field(default_factory=list)  # per chunk boundary: landmarks kept under their ids
    problems: dict[str, list] = field(default_factory=dict)
    reason: str | None = None
    output: str | None = None

    @property
    def throughput(self) -> float:
        """Frames per second of task time (0 when nothing ran)."""
        return self.frames / self.seconds if self.seconds > 0 else 0.0

    @property
    def points_per_frame(self) -> float:
        return self.estimates / self.published_frames if self.published_frames else 0.0

    @property
    def problem_count(self) -> int:
        return sum(int(n) for n, _ in self.problems.values())


def save_state(folder: Path, outcome: BagOutcome) -> None:
    """``folder/batch.json``, written whole or not at all."""
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f'{STATE_FILE}.tmp'
    tmp.write_text(json.dumps(asdict(outcome), indent=1), encoding='utf-8')
    tmp.replace(folder / STATE_FILE)


def load_state(folder: Path) -> BagOutcome | None:
    """The outcome an earlier run saved in ``folder`` (None: none, or unreadable)."""
    try:
        data = json.loads((folder / STATE_FILE).read_text(encoding='utf-8'))
        return BagOutcome(**data)
    except (OSError, ValueError, TypeError):
        return None


def bag_report(outcome: BagOutcome) -> str:
    """``report.md`` of one bag."""
    lines = [f'# {outcome.name}', '', f'- input: `{outcome.bag}`', f'- status: {outcome.status}'
             + (f' -- {outcome.reason}' if outcome.reason else ''),
             f'- output bag: `{outcome.output}`' if outcome.output else '- output bag: none',
             f'- frames replayed: {outcome.frames} ({outcome.published_frames} with estimates published)',
             f'- estimates published: {outcome.estimates} ({outcome.points_per_frame:.1f} points per frame)',
             f'- task time: {outcome.seconds:.1f} s ({outcome.throughput:.1f} pairs/s)',
             f'- chunks: {outcome.chunks}']
    if outcome.continued:
        lines.append('- landmarks continued across each chunk boundary (ids kept, estimates joined): '
                     + ', '.join(map(str, outcome.continued)))
    lines += ['', '## Problems', '']
    if not outcome.problems:
        lines.append('none')
    else:
        lines += ['| count | kind (first occurrence) |', '|---:|---|']
        lines += [f'| {n} | {first} |' for n, first in sorted(outcome.problems.values(), key=lambda p: -p[0])]
    return '\n'.join(lines) + '\n'


def summary_table(outcomes: list[BagOutcome], *, wall_s: float) -> str:
    """The table over all bags with a total row (markdown; printed as is)."""
    rows = ['| bag | status | frames | points | pairs/s | problems |', '|---|---|---:|---:|---:|---|']
    for o in outcomes:
        what = o.reason if o.status == FAILED else (f'{o.problem_count} ({len(o.problems)} kinds)'
                                                    if o.problems else '0')
        rows.append(f'| {o.name} | {o.status} | {o.frames} | {o.estimates} | {o.throughput:.1f} | {what} |')
    ran = [o for o in outcomes if o.status == DONE]
    frames = sum(o.frames for o in ran)
    mean = sum(o.throughput for o in ran) / len(ran) if ran else 0.0
    failed = sum(o.status == FAILED for o in outcomes)
    rows.append(f'| **{len(outcomes)} bags** | {len(ran)} done, {sum(o.status == SKIPPED for o in outcomes)} '
                f'skipped, {failed} failed | {frames} | {sum(o.estimates for o in ran)} | {mean:.1f} mean '
                f'| {sum(o.problem_count for o in outcomes)} |')
    total = f'{frames / wall_s:.1f} pairs/s over the batch ({wall_s:.1f} s)' if frames and wall_s > 0 else ''
    return '\n'.join(rows) + ('\n\n' + total if total else '') + '\n'


def write_reports(output: Path, outcomes: list[BagOutcome], *, wall_s: float) -> str:
    """Each bag's ``report.md`` (of this run's bags) and ``output/summary.md``; the summary's text."""
    for o in outcomes:
        if o.status != SKIPPED:
            (output / o.name).mkdir(parents=True, exist_ok=True)
            (output / o.name / REPORT_FILE).write_text(bag_report(o), encoding='utf-8')
    text = summary_table(outcomes, wall_s=wall_s)
    (output / SUMMARY_FILE).write_text('# replay-batch\n\n' + text, encoding='utf-8')
    return text
