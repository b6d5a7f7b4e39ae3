"""The pairing link as a QR Code (segno), drawn in a terminal or as an image for the GUI."""

from __future__ import annotations

import io

import segno

QUIET_ZONE_MODULES = 4


def pairing_qr(url: str) -> segno.QRCode:
    """A full QR Code (never a Micro QR, which phone cameras do not read) at level M or better."""
    return segno.make_qr(url, error="m")


def terminal_qr(url: str) -> str:
    """``url`` in Unicode half blocks, two module rows a line, for a dark-background terminal:
    light modules are the glyphs (the terminal's foreground colour), dark ones spaces; "" when
    the link is too long for a QR Code."""
    out = io.StringIO()
    try:
        code = pairing_qr(url)
    except segno.DataOverflowError:  # a chosen token too long for any QR Code: links only
        return ""
    code.terminal(out=out, compact=True, border=QUIET_ZONE_MODULES)
    return out.getvalue()


def image_qr(url: str) -> str | None:
    """``url`` as an SVG data URI (black on white, which every phone camera reads), for the GUI
    to show a second phone; None when the link is too long for a QR Code."""
    try:
        code = pairing_qr(url)
    except segno.DataOverflowError:
        return None
    return str(code.svg_data_uri(scale=8, border=QUIET_ZONE_MODULES, dark="#000", light="#fff"))
