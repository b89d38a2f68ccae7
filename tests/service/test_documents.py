"""Who gets a document gzip-encoded: the Accept-Encoding rules of RFC 9110 section 12.5.3."""

from __future__ import annotations

import pytest

from ocu.api.documents import accepts_gzip


@pytest.mark.parametrize(
    ("header", "gzip"),
    [
        ("gzip, deflate, br", True),
        ("GZIP", True),
        ("gzip;q=0.5", True),
        ("gzip; q=0", False),
        ("gzip;Q=0", False),
        ("gzip;foo=1;q=0.5", True),
        ("*", True),
        ("*, gzip;q=0", False),  # the explicit entry decides
        ("*;q=0, gzip", True),
        ("identity, *;q=0", False),
        ("identity", False),
        ("x-gzip", False),
        ("", False),
        ("gzip;q=nonsense", False),
    ],
)
def test_gzip_only_where_the_client_takes_it(header: str, gzip: bool) -> None:
    assert accepts_gzip(header) is gzip
