"""MkDocs hook: the reference pages' markers ``<!-- hil-reference: NAME -->`` replaced by
what the code generates (``io_bridge.docs``), at every build."""

from io_bridge.docs import fill


def on_page_markdown(markdown, page, config, files):
    return fill(markdown)
