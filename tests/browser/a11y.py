"""Accessibility checks on a page: axe-core's WCAG 2.2 AA rules, and the sizes issue 18 asks for.

Each check returns a list of readable problems, empty when there is none, so a test can assert
on all of them at once and print what is wrong where.
"""

from __future__ import annotations

from typing import Any

import pytest

# WCAG 2.0, 2.1 and 2.2 at levels A and AA, plus axe's best practices (headings, landmarks).
AXE_TAGS = ["wcag2a", "wcag2aa", "wcag21a", "wcag21aa", "wcag22aa", "best-practice"]
MIN_TARGET_PX = 44.0  # issue 18: above WCAG 2.2 AA's 24 px, for hands that shake
MIN_TEXT_PX = 16.0
MIN_FOCUS_RING_PX = 3.0
MIN_FOCUS_CONTRAST = 3.0  # the ring against the page behind it (WCAG 2.4.13)


def axe_problems(page: Any) -> list[str]:
    """axe-core's violations, and any text whose contrast it could not measure, one per element.

    Contrast axe cannot measure (text over a picture or a gradient) is checked by nobody, so it
    counts as a problem too: such text needs a solid background of its own. Symbols alone (the
    ✓ beside "Press it") are not text to measure: they share the words' colours.
    """
    axe_module = pytest.importorskip("axe_playwright_python.sync_playwright")
    options = {
        "runOnly": {"type": "tag", "values": AXE_TAGS},
        "resultTypes": ["violations", "incomplete"],
    }
    response = axe_module.Axe().run(page, options=options).response
    found = [(v, "violation") for v in response["violations"]]
    found += [(v, "unmeasured") for v in response["incomplete"] if v["id"] == "color-contrast"]
    problems = []
    for rule, kind in found:
        for node in rule["nodes"]:
            why = {(check.get("data") or {}).get("messageKey") for check in node.get("any", [])}
            if kind == "unmeasured" and why & {"nonBmp", "shortTextContent"}:
                continue
            summary = " ".join((node.get("failureSummary") or "").split())
            problems.append(f"{kind} {rule['id']} at {node['target']}: {summary}")
    return problems


_SIZES_SCRIPT = """
([minTarget, minText]) => {
  const out = [];
  const name = (el) => el.id ? `#${el.id}` : el.dataset.testid ?? el.className ?? el.tagName;
  const shown = (el) => el.checkVisibility({ visibilityProperty: true, opacityProperty: true });
  for (const el of document.querySelectorAll("button, input, [tabindex], [role=radio], canvas")) {
    if (!shown(el)) continue;
    const r = el.getBoundingClientRect();
    if (r.width < minTarget || r.height < minTarget) {
      out.push(`target ${name(el)} is ${r.width.toFixed(0)}×${r.height.toFixed(0)} px`);
    }
  }
  for (const el of document.querySelectorAll("body *")) {
    if (!shown(el) || el.closest(".visually-hidden")) continue;
    const text = [...el.childNodes].filter((n) => n.nodeType === 3 && n.textContent.trim());
    const size = parseFloat(getComputedStyle(el).fontSize);
    if (text.length && size < minText) {
      out.push(`text of ${name(el)} is ${size} px: ${text[0].textContent.trim()}`);
    }
  }
  return out;
}
"""


def size_problems(page: Any) -> list[str]:
    """Touch targets under 44 CSS px either way, and text under 16 px, among what is shown."""
    return list(page.evaluate(_SIZES_SCRIPT, [MIN_TARGET_PX, MIN_TEXT_PX]))


_CLIPPED_SCRIPT = """
() => {
  const out = [];
  const name = (el) => el.id ? `#${el.id}` : el.dataset.testid ?? el.className ?? el.tagName;
  for (const el of document.querySelectorAll("body, body *")) {
    if (!el.checkVisibility() || el.closest(".visually-hidden")) continue;
    const { overflowX, overflowY } = getComputedStyle(el);
    const cuts = el.tagName === "BUTTON" || overflowX !== "visible" || overflowY !== "visible";
    const [w, h, sw, sh] = [el.clientWidth, el.clientHeight, el.scrollWidth, el.scrollHeight];
    if (cuts && h > 0 && (sh > h + 1 || sw > w + 1)) {
      out.push(`${name(el)}: content ${sw}×${sh} in ${w}×${h}`);
    }
    for (const node of el.childNodes) {
      if (node.nodeType !== 3 || !node.textContent.trim()) continue;
      const range = document.createRange();
      range.selectNodeContents(node);
      const r = range.getBoundingClientRect();
      const off = r.left < -0.5 || r.top < -0.5;
      if (off || r.right > innerWidth + 0.5 || r.bottom > innerHeight + 0.5) {
        out.push(`text of ${name(el)} leaves the screen: ${node.textContent.trim()}`);
      }
    }
  }
  return out;
}
"""


def clipped_problems(page: Any) -> list[str]:
    """Content cut off by its box (a scrolled or hidden overflow, text spilling out of a button)
    or text off the screen."""
    return list(page.evaluate(_CLIPPED_SCRIPT))


_FOCUS_SCRIPT = """
([minWidth, minContrast]) => {
  const el = document.activeElement;
  if (!el || el === document.body) return "nothing has the focus";
  const cs = getComputedStyle(el);
  const width = parseFloat(cs.outlineWidth);
  if (cs.outlineStyle === "none" || width < minWidth) {
    return `${el.id}: focus ring ${cs.outlineStyle} ${cs.outlineWidth}`;
  }
  const lum = (rgb) => {
    const [r, g, b] = rgb.match(/[\\d.]+/g).slice(0, 3).map((v) => {
      const c = Number(v) / 255;
      return c <= 0.03928 ? c / 12.92 : ((c + 0.055) / 1.055) ** 2.4;
    });
    return 0.2126 * r + 0.7152 * g + 0.0722 * b;
  };
  // The ring sits outside the control, on the page: the nearest opaque background behind it.
  let behind = el.parentElement;
  let bg = "rgb(0, 0, 0)";
  for (; behind; behind = behind.parentElement) {
    const c = getComputedStyle(behind).backgroundColor;
    if (!/rgba\\(.*, 0\\)$/.test(c) && c !== "transparent") { bg = c; break; }
  }
  const [hi, lo] = [lum(cs.outlineColor), lum(bg)].sort((a, b) => b - a);
  const contrast = (hi + 0.05) / (lo + 0.05);
  return contrast >= minContrast ? "" : `${el.id}: focus ring contrast ${contrast.toFixed(1)}:1`;
}
"""


def focus_ring_problem(page: Any) -> str:
    """Why the focused element's ring is not clearly visible; empty when it is."""
    return str(page.evaluate(_FOCUS_SCRIPT, [MIN_FOCUS_RING_PX, MIN_FOCUS_CONTRAST]))


def page_problems(page: Any) -> list[str]:
    """Every check above on the page as it is."""
    return axe_problems(page) + size_problems(page) + clipped_problems(page)


def problems_in_every_viewport(page: Any, viewports: dict[str, dict[str, int]]) -> list[str]:
    """The problems of the page at each viewport in turn (the phone turned, a tablet): the same
    browser context resized, so a state is reached once, not once per size."""
    problems = []
    for name, size in viewports.items():
        page.set_viewport_size(size)
        # Two animation frames: the layout of the new size has been computed and painted.
        page.evaluate(
            "() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))"
        )
        width = page.evaluate("() => window.innerWidth")
        assert width == size["width"], f"{name}: the page is {width} px wide"
        problems += [f"{name}: {problem}" for problem in page_problems(page)]
    return problems
