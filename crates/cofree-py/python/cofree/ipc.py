"""The iceoryx2 side of the `cofreed` IPC (`cofree.vla`): service names and quality of
service (`IpcSettings`, the daemon's ``IpcConfig`` defaults), the node, and opening a
publish-subscribe or event service (created with these settings when it does not exist yet).
Needs the ``iceoryx2`` package (0.10.0) when a service is opened."""

from __future__ import annotations

from typing import Any

__all__ = ["IpcSettings", "import_iceoryx2", "open_node", "pubsub_service", "event_service"]


class IpcSettings:
    """Service names and quality of service; the defaults equal the daemon's ``IpcConfig``.

    The side that creates a service fixes its settings; this module opens an existing service
    without requirements (only the payload type must match) and creates it with these
    settings only when it does not exist yet.
    """

    def __init__(
        self,
        prefix: str = "cofree",
        *,
        node_name: str = "cofree-vla",
        chunk_service: str | None = None,
        chunk_event: str | None = None,
        status_service: str | None = None,
        status_event: str | None = None,
        objects_service: str | None = None,
        subscriber_buffer: int = 32,
        chunk_history: int = 0,
        status_history: int = 1,
        status_buffer: int = 4,
        max_publishers: int = 4,
        max_subscribers: int = 8,
        max_event_ports: int = 16,
        max_nodes: int = 32,
    ) -> None:
        self.node_name = node_name
        self.chunk_service = chunk_service or f"{prefix}/chunks"
        self.chunk_event = chunk_event or f"{prefix}/chunks/notify"
        self.status_service = status_service or f"{prefix}/status"
        self.status_event = status_event or f"{prefix}/status/notify"
        self.objects_service = objects_service or f"{prefix}/objects"
        self.subscriber_buffer = subscriber_buffer
        self.chunk_history = chunk_history
        self.status_history = status_history
        self.status_buffer = status_buffer
        self.max_publishers = max_publishers
        self.max_subscribers = max_subscribers
        self.max_event_ports = max_event_ports
        self.max_nodes = max_nodes


def import_iceoryx2() -> Any:
    """The ``iceoryx2`` module (an `ImportError` that names the package when missing)."""
    try:
        import iceoryx2
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("cofree.vla needs the iceoryx2 package: pip install iceoryx2==0.10.0") from e
    return iceoryx2


def open_node(iox: Any, name: str) -> Any:
    """An IPC node named `name` that leaves signal handling to the process."""
    return (
        iox.NodeBuilder.new()
        .name(iox.NodeName.new(name))
        .signal_handling_mode(iox.SignalHandlingMode.Disabled)
        .create(iox.ServiceType.Ipc)
    )


def _open_or_create(open_fn: Any, create_fn: Any, what: str) -> Any:
    """Opens without requirements; creates with our settings when missing (a race retries)."""
    errors = []
    for _ in range(3):
        try:
            return open_fn()
        except Exception as e:  # noqa: BLE001 - iceoryx2 raises its own exception classes
            errors.append(f"open: {e!r}")
        try:
            return create_fn()
        except Exception as e:  # noqa: BLE001 - as above
            errors.append(f"create: {e!r}")
    raise RuntimeError(f"cannot open or create iceoryx2 service {what}: {'; '.join(errors)}")


def pubsub_service(
    iox: Any, node: Any, name: str, payload: Any, history: int, buffer: int, s: IpcSettings
) -> Any:
    """The publish-subscribe service `name` of `payload` (an iceoryx2 payload type; created with `history`, subscriber
    `buffer` and the limits of `s` when missing)."""

    def builder() -> Any:
        return node.service_builder(iox.ServiceName.new(name)).publish_subscribe(payload)

    def create() -> Any:
        return (
            builder()
            .history_size(history)
            .subscriber_max_buffer_size(buffer)
            .max_publishers(s.max_publishers)
            .max_subscribers(s.max_subscribers)
            .max_nodes(s.max_nodes)
            .enable_safe_overflow(True)
            .create()
        )

    return _open_or_create(lambda: builder().open(), create, f"`{name}` ({payload.type_name()})")


def event_service(iox: Any, node: Any, name: str, s: IpcSettings) -> Any:
    """The event service `name` (created with the limits of `s` when missing)."""

    def builder() -> Any:
        return node.service_builder(iox.ServiceName.new(name)).event()

    def create() -> Any:
        return (
            builder()
            .max_notifiers(s.max_event_ports)
            .max_listeners(s.max_event_ports)
            .max_nodes(s.max_nodes)
            .create()
        )

    return _open_or_create(lambda: builder().open(), create, f"`{name}` (event)")
