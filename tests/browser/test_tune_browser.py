"""The tune app in a real browser: its tab title, a threshold moved by the keyboard
changes the config and the pseudo-labels' quality, and the Review page opens."""

from __future__ import annotations

import re

from .conftest import REPO, free_port, server

CAPTION = re.compile(r"pair\(s\) scored, config (\w+)")


def _metric(page, label: str) -> str:
    box = page.locator('[data-testid="stMetric"]').filter(has_text=label)
    return box.locator('[data-testid="stMetricValue"]').inner_text()


def _digest(page) -> str:
    return CAPTION.search(page.get_by_text(CAPTION).inner_text()).group(1)


def test_a_threshold_moved_in_the_browser_relabels_and_review_opens(page, tmp_path):
    from playwright.sync_api import expect

    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    args = ["tune", "--data", str(REPO / "sample_logs"), "--port", str(port)]
    with server(args, url + "_stcore/health", tmp_path / "tune.log"):
        page.goto(url)
        # the initial HTML says "Streamlit"; the app's page config replaces it
        expect(page).to_have_title("SemanticFlow workbench")
        expect(page.get_by_text(CAPTION)).to_be_visible()
        before, iou = _digest(page), _metric(page, "ψ IoU")
        assert re.fullmatch(r"0\.\d{3}", iou)

        tau = page.get_by_role("slider", name="ratio_tau")
        assert tau.input_value() == "0.02"
        tau.focus()
        tau.press("End")  # the slider's maximum, 0.5: far fewer points pass as dynamic
        expect(page.get_by_text(CAPTION)).not_to_have_text(re.compile(before))
        assert tau.input_value() == "0.5"
        expect(page.locator('[data-testid="stMetric"]').filter(has_text="ψ IoU")).not_to_have_text(
            re.compile(re.escape(iou))
        )

        page.get_by_role("link", name="Review").click()
        expect(page.get_by_role("heading", name="Review the label failures")).to_be_visible()
        expect(page).to_have_url(re.compile(r"/review$"))
