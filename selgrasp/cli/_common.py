"""What the commands share: output locations checked before work, progress, the torch extra's segmenter."""

from __future__ import annotations

import sys

from ..errors import UsageError


def checked_output(kind, path: str, what: str = "--out", **options):
    """``OutputFile`` / ``OutputFolder`` for ``path``, checked before any work (a usage error if unusable)."""
    try:
        return kind(path, what=what, **options)
    except ValueError as err:
        raise UsageError(str(err)) from None


def progress_bar(total: int | None, unit: str):
    """A ``progress`` callback for long work: on a terminal a tqdm bar (count, rate, ETA; the latest message
    beside it), elsewhere (a log file) one line per call on stderr. ``total``: the calls to come, if known."""
    if not sys.stderr.isatty():
        return lambda message, steps=1: print(f"  {message}", file=sys.stderr, flush=True)
    from tqdm import tqdm

    bar = tqdm(total=total, unit=unit, file=sys.stderr, dynamic_ncols=True, smoothing=0.1)

    def advance(message, steps: int = 1) -> None:
        bar.set_postfix_str(str(message)[-70:], refresh=False)
        bar.update(steps)
        if total is not None and bar.n >= total:
            bar.close()

    return advance


def maskrcnn_module(what: str):
    """``selgrasp.models.segmentation.maskrcnn``, or an exit naming the torch extra that ``what`` needs."""
    try:
        from ..models.segmentation import maskrcnn
    except ImportError as err:
        raise UsageError(f"{what} needs the torch extra (pip install 'selgrasp[torch]'): {err}") from None
    return maskrcnn
