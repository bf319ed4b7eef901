"""The size limit of scenario uploads, enforced at the upload's first websocket message.

viser's upload button sends a FileTransferStartUpload message (name, declared size, part
count), then 512 KiB parts; viser buffers every part and calls on_upload with the whole file.
viser has no size option, so ``UploadGuard`` wraps its two handlers on the websocket (private
API of viser 1.1.1): a start message over the limit never opens a transfer, so its parts are
dropped one by one as they arrive (nothing is held); a transfer whose parts outgrow the limit
(a client that understates the size) is dropped at that part. Where viser's internals differ
the guard is not installed (a warning on stderr) and the scenario panel's own size check
refuses the file after viser has received all of it.
"""
from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable

from core import api

from .text import MAX_NAME_CHARS, describe, one_line, size_text

MAX_UPLOAD_BYTES = api.MAX_SCENARIO_BYTES
"""Largest scenario upload accepted: the loader's own limit on a scenario file (4 MiB)."""
MAX_RECORDING_BYTES = api.MAX_DWELL_FILE_BYTES
"""Largest STANAG 4607 upload accepted: the reader's own limit on a file (64 MiB)."""
SCENARIO_FILE = "a scenario file"
RECORDING_FILE = "a STANAG 4607 file"


def too_big(filename, size: int, limit: int = MAX_UPLOAD_BYTES, what: str = SCENARIO_FILE) -> str:
    """The refusal of an upload over its limit (one line, naming the file)."""
    return (f"Upload refused: {one_line(filename, MAX_NAME_CHARS)}: {size_text(size)} is over the "
            f"{size_text(limit)} limit of {what}")


def _handler_index(handlers: list, viser_handler) -> int:
    """Where viser's handler (or a guard wrapping it, which names it ``viser_handler``) is in the
    websocket's list of handlers of a message type; ValueError if neither is."""
    for i, h in enumerate(handlers):
        if h == viser_handler or getattr(h, "viser_handler", None) == viser_handler:
            return i
    raise ValueError("viser's upload handler not found")


class UploadGuard:
    """Refuses uploads to one upload button over ``limit`` bytes (default MAX_UPLOAD_BYTES; the
    refusal names ``what`` the button takes) at their first message.

    ``on_refused(message)`` shows a refusal (called on a thread of its own, never on viser's
    event loop). The transfer table (client id -> its last upload's transfer id) is written on
    viser's event loop and read on the callback pool, by single dict operations only: the event
    loop never waits for the dashboard's lock.
    """

    def __init__(self, server, upload_handle, on_refused: Callable[[str], None], limit: int = MAX_UPLOAD_BYTES,
                 what: str = SCENARIO_FILE):
        self._server = server
        self._limit, self._what = int(limit), what
        self._uuid = upload_handle._impl.uuid
        self._on_refused = on_refused
        self._transfers: dict[int, str] = {}
        self._messages = None  # viser's message module, once the guard is in
        if not self._install():
            print("[gmti-bias] upload size guard not installed (viser internals differ): an oversized "
                  "upload is refused after viser has received it", file=sys.stderr, flush=True)

    def _install(self) -> bool:
        try:
            from viser import _messages

            gui = self._server.gui
            handlers = self._server._websock_server._incoming_handlers
            starts = handlers[_messages.FileTransferStartUpload]
            parts = handlers[_messages.FileTransferPart]
            i_start = _handler_index(starts, gui._handle_file_transfer_start)
            i_part = _handler_index(parts, gui._handle_file_transfer_part)
            # viser's handlers, or the guard of another upload button wrapping them (it passes
            # every other button's messages on): each guard wraps the one before
            orig_start, orig_part = starts[i_start], parts[i_part]
            states = gui._current_file_upload_states
        except (ImportError, AttributeError, KeyError, ValueError):
            return False
        self._messages = _messages
        uuid, limit = self._uuid, self._limit

        def on_start(client_id, message):
            if message.source_component_uuid != uuid:
                return orig_start(client_id, message)
            if message.size_bytes > limit or message.size_bytes < 0 or message.part_count < 0:
                return self._refuse(client_id, message.transfer_uuid, message.filename, message.size_bytes)
            self._transfers[client_id] = message.transfer_uuid
            return orig_start(client_id, message)

        def on_part(client_id, message):
            state = states.get(message.transfer_uuid)
            if (state is not None and message.source_component_uuid == uuid
                    and state["transferred_bytes"] + len(message.content) > limit):
                states.pop(message.transfer_uuid, None)
                return self._refuse(client_id, message.transfer_uuid, state["filename"],
                                    max(state["total_bytes"], state["transferred_bytes"] + len(message.content)))
            return orig_part(client_id, message)

        on_start.viser_handler = getattr(orig_start, "viser_handler", orig_start)
        on_part.viser_handler = getattr(orig_part, "viser_handler", orig_part)
        starts[i_start], parts[i_part] = on_start, on_part
        return True

    def take_transfer(self, client_id) -> str | None:
        """The transfer id of a client's last upload, forgotten (None if unknown)."""
        return self._transfers.pop(client_id, None)

    def _refuse(self, client_id, transfer_uuid, filename, size):
        threading.Thread(target=self._refused, args=(client_id, transfer_uuid, filename, size),
                         name="upload-refused", daemon=True).start()

    def _refused(self, client_id, transfer_uuid, filename, size):
        """An upload over the limit (a thread of its own, not viser's event loop): the message in
        every page's error box; the uploading page's upload state ended (its button enabled
        again) and its upload notice replaced by the refusal."""
        msg = too_big(filename, size, self._limit, self._what)
        self._on_refused(msg)
        client = self._server.get_clients().get(client_id)
        if client is None:
            return
        try:
            client._websock_connection.queue_message(self._messages.FileTransferPartAck(
                source_component_uuid=self._uuid, transfer_uuid=transfer_uuid,
                transferred_bytes=size, total_bytes=size))
            client.flush()
        except Exception as exc:  # noqa: BLE001 - the error box has the message
            print(f"[gmti-bias] upload state not ended: {describe(exc)}", file=sys.stderr)
            return
        self.replace_notice(client_id, transfer_uuid, msg)

    def replace_notice(self, client_id, transfer_uuid, msg, waits_s=(0.3, 1.0, 2.5)):
        """Replace viser's "File uploaded successfully" notice of an upload, in the page that
        sent it, by a red refusal. The page shows its notice (id "upload-<transfer id>") once it
        has the last acknowledgement, so the replacement is sent after each of ``waits_s``
        (one that came first would be overwritten; on a loaded machine the acknowledgement may
        take a second; the same update again changes nothing). Sleeps: never call it holding
        the dashboard's lock."""
        messages = self._messages
        client = self._server.get_clients().get(client_id)
        if messages is None or client is None or transfer_uuid is None:
            return
        try:
            slept = 0.0
            for wait in waits_s:
                time.sleep(max(0.0, wait - slept))
                slept = wait
                client._websock_connection.queue_message(messages.NotificationUpdateMessage(
                    f"upload-{transfer_uuid}", messages.NotificationProps(
                        title="Upload refused", body=one_line(msg), loading=False, with_close_button=True,
                        auto_close_seconds=15.0, color="red")))
                client.flush()
        except Exception as exc:  # noqa: BLE001 - a notice is a nicety; the error box has the message
            print(f"[gmti-bias] upload notice not replaced: {describe(exc)}", file=sys.stderr)
