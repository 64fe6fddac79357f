"""Inputs the loop refuses: `InputRejected` (with a short reason) and the stamp gate."""


class InputRejected(ValueError):
    """An incoming message that cannot be used; `reason` is a short counter key."""

    def __init__(self, reason, detail):
        super().__init__(f'{reason}: {detail}')
        self.reason = reason


def check_newer(stamp_ns, last_ns):
    """Refuse a stamp not newer than `last_ns`: `duplicate` (equal) or `stale` (older)."""
    if stamp_ns == last_ns:
        raise InputRejected('duplicate', f'stamp {stamp_ns} already processed')
    if stamp_ns < last_ns:
        raise InputRejected('stale', f'stamp {stamp_ns} older than {last_ns}')
