"""Which categories a session may search for: the served model's classes (pure)."""

from __future__ import annotations

from collections.abc import Sequence


class UnknownCategory(ValueError):
    """A category the served model has no class for; ``categories`` are the ones it has.

    The HTTP layer answers 422 ``UNKNOWN_CATEGORY``.
    """

    def __init__(self, category: str, categories: Sequence[str]) -> None:
        self.category = category
        self.categories = tuple(categories)
        shown = category if len(category) <= 64 else category[:64] + "..."  # no echo of a flood
        super().__init__(f"unknown category '{shown}'; one of {', '.join(self.categories)}")


def check_category(category: str, categories: Sequence[str]) -> None:
    """Raise UnknownCategory unless category is one of categories."""
    if category not in categories:
        raise UnknownCategory(category, categories)


class CategoryNotServed(ValueError):
    """A session's category that the served model has no class for (the session was made
    under another model): its panorama's images cannot be scored for it.

    The HTTP layer answers 409 ``CATEGORY_NOT_SERVED``.
    """

    def __init__(self, category: str, categories: Sequence[str]) -> None:
        self.category = category
        self.categories = tuple(categories)
        super().__init__(
            f"this session searches for '{category}', which the served model does not score "
            f"(its classes: {', '.join(self.categories)})"
        )
