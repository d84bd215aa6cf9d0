"""Taking serialized messages with their publisher's gid, all that a subscription holds at once.

rclpy (Jazzy, 7.1) hands a callback with two arguments a message-info dict of source_timestamp,
received_timestamp, publication_sequence_number and reception_sequence_number: no publisher gid, which the
middleware does report (rmw_message_info_t.publisher_gid). And its executor takes one message per subscription per
wait, with a task and two guard-condition triggers around each: a few thousand messages a second on this machine.
``RawTaker`` calls rcl_take_serialized_message itself (ctypes, from the librcl rclpy has loaded) for the
gid, and ``DrainingExecutor`` takes every message a ready subscription holds (up to ``batch``) in one go.

Where librcl cannot be bound (another platform, another ABI), ``RawTaker.available`` is False and the
subscriptions' own callbacks run as usual, with rclpy's message info (sequence numbers, gid unknown).
The structures follow the installed headers (include/rmw/rmw/types.h: RMW_GID_STORAGE_SIZE 16).
"""

from __future__ import annotations

import ctypes
from typing import Callable

RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401
GID_SIZE = 16  # RMW_GID_STORAGE_SIZE in Jazzy (24 before Iron)


class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p), ("reallocate", ctypes.c_void_p),
                ("zero_allocate", ctypes.c_void_p), ("state", ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):  # rcutils_uint8_array_t = rmw_serialized_message_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * GID_SIZE)]


class _ErrorString(ctypes.Structure):  # rcutils_error_string_t
    _fields_ = [("str", ctypes.c_char * 1024)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64), ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


def _loaded_library(name: str) -> ctypes.CDLL:
    """The shared library ``name`` this process has loaded (rclpy's librcl, not a second copy)."""
    with open("/proc/self/maps") as maps:
        for line in maps:
            path = line.split()[-1]
            if path.endswith("/" + name):
                return ctypes.CDLL(path)
    raise OSError(f"{name} is not loaded (import rclpy first)")


class RawTaker:
    """``take(subscription)`` -> (serialized bytes, publication sequence number, publisher gid hex) or None."""

    def __init__(self) -> None:
        import rclpy  # noqa: F401 (loads librcl)

        self.available, self.reason = False, ""
        self.buffers: dict[int, _Uint8Array] = {}
        try:
            rcl, rcutils = _loaded_library("librcl.so"), _loaded_library("librcutils.so")
            self._take = rcl.rcl_take_serialized_message
            self._take.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array), ctypes.POINTER(_MessageInfo),
                                   ctypes.c_void_p]
            self._take.restype = ctypes.c_int
            rcutils.rcutils_get_default_allocator.restype = _Allocator
            self._allocator = rcutils.rcutils_get_default_allocator()
            self._init = rcutils.rcutils_uint8_array_init
            self._init.argtypes = [ctypes.POINTER(_Uint8Array), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
            self._fini = rcutils.rcutils_uint8_array_fini
            self._fini.argtypes = [ctypes.POINTER(_Uint8Array)]
            self._error = rcutils.rcutils_get_error_string
            self._error.restype = _ErrorString
            self._reset_error = rcutils.rcutils_reset_error
        except (OSError, AttributeError) as exc:
            self.reason = f"{type(exc).__name__}: {exc}"
            return
        self.info = _MessageInfo()
        self.available = True

    def _buffer(self, subscription) -> _Uint8Array:
        key = id(subscription)
        if key not in self.buffers:
            buffer = _Uint8Array()
            if self._init(ctypes.byref(buffer), 1024, ctypes.byref(self._allocator)) != RCL_RET_OK:
                raise MemoryError("rcutils_uint8_array_init failed")
            self.buffers[key] = buffer
        return self.buffers[key]

    def take(self, subscription) -> tuple[bytes, int, str] | None:
        """One message of ``subscription`` (an rclpy Subscription, raw or not), or None when it holds none."""
        buffer, info = self._buffer(subscription), self.info
        with subscription.handle:
            ret = self._take(subscription.handle.pointer, ctypes.byref(buffer), ctypes.byref(info), None)
        if ret == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        if ret != RCL_RET_OK:
            message = self._error().str.decode(errors="replace")
            self._reset_error()
            raise RuntimeError(f"rcl_take_serialized_message on {subscription.topic_name}: {ret} {message}")
        data = ctypes.string_at(buffer.buffer, buffer.buffer_length)
        return data, int(info.publication_sequence_number), bytes(info.publisher_gid.data).hex()

    def close(self) -> None:
        for buffer in self.buffers.values():
            self._fini(ctypes.byref(buffer))
        self.buffers.clear()


def make_draining_executor(taker: RawTaker, drains: dict, batch: int = 2000):
    """A SingleThreadedExecutor that, for a subscription in ``drains`` (Subscription -> handle(data, sequence,
    gid)), takes up to ``batch`` messages at once with ``taker`` and hands each to its handler; other entities
    (and every subscription when ``taker`` is not available) go the usual way."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.exceptions import InvalidHandle

    class DrainingExecutor(SingleThreadedExecutor):
        def _take_subscription(self, sub):
            handle: Callable | None = drains.get(sub) if taker.available else None
            if handle is None:
                return super()._take_subscription(sub)
            taken = []
            try:
                for _ in range(batch):
                    message = taker.take(sub)
                    if message is None:
                        break
                    taken.append(message)
            except InvalidHandle:  # destroyed meanwhile: as rclpy does, nothing to do
                pass
            if not taken:
                return None

            async def _execute():
                for message in taken:
                    handle(*message)

            return _execute

    return DrainingExecutor()
