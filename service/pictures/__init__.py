"""Pictures the server draws: the session map (``GET /v1/sessions/{id}/map.png``)."""

from service.pictures.session_map import (
    SessionPicture,
    picture_view,
    render_session_image,
    render_session_png,
    session_picture,
)

__all__ = [
    "SessionPicture",
    "picture_view",
    "render_session_image",
    "render_session_png",
    "session_picture",
]
