//! The other ports: a chunk publisher (tests and tools), the status publisher and a status
//! subscriber.

use super::*;

/// A chunk publisher (tests, replay and demo tools; the VLA uses `cofree.vla` in Python).
pub struct ChunkPublisher {
    publisher: Publisher<Svc, ChunkPayload, ()>,
    notifier: Notifier<Svc>,
    _services: Services<ChunkPayload>,
    name: String,
}

impl ChunkPublisher {
    /// Opens (or creates) the chunk and event services. `cfg.node_name` names the node.
    pub fn new(cfg: &IpcConfig) -> Result<ChunkPublisher, IpcError> {
        let services = chunk_services(cfg)?;
        let (publisher, notifier) = services.publisher()?;
        Ok(ChunkPublisher {
            publisher,
            notifier,
            _services: services,
            name: cfg.chunk_service.clone(),
        })
    }

    /// Sends a copy of `payload` and notifies the event; returns the subscribers reached.
    pub fn publish(&self, payload: &ChunkPayload) -> Result<usize, IpcError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(iox("loan", &self.name))?;
        let n = sample
            .write_payload(*payload)
            .send()
            .map_err(iox("send", &self.name))?;
        self.notifier.notify().map_err(iox("notify", &self.name))?;
        Ok(n)
    }
}

/// The daemon's status output: a publisher on `status_service` and a notifier on
/// `status_event`.
pub struct StatusPublisher {
    publisher: Publisher<Svc, StatusPayload, ()>,
    notifier: Notifier<Svc>,
    _services: Services<StatusPayload>,
    name: String,
}

impl StatusPublisher {
    /// Opens (or creates) the status and event services.
    pub fn new(cfg: &IpcConfig) -> Result<StatusPublisher, IpcError> {
        let services = status_services(cfg)?;
        let (publisher, notifier) = services.publisher()?;
        Ok(StatusPublisher {
            publisher,
            notifier,
            _services: services,
            name: cfg.status_service.clone(),
        })
    }

    /// Publishes one status and notifies; returns the subscribers reached.
    pub fn publish(&self, status: &StatusPayload) -> Result<usize, IpcError> {
        let n = self
            .publisher
            .send_copy(*status)
            .map_err(iox("send", &self.name))?;
        self.notifier.notify().map_err(iox("notify", &self.name))?;
        Ok(n)
    }
}

/// A status subscriber (tests and tools; the VLA uses `cofree.vla.StatusSubscriber`).
pub struct StatusSubscriber {
    subscriber: Subscriber<Svc, StatusPayload, ()>,
    listener: Listener<Svc>,
    _services: Services<StatusPayload>,
    name: String,
}

impl StatusSubscriber {
    /// Opens (or creates) the status and event services.
    pub fn new(cfg: &IpcConfig) -> Result<StatusSubscriber, IpcError> {
        let services = status_services(cfg)?;
        let (subscriber, listener) = services.subscriber(cfg.status_buffer)?;
        Ok(StatusSubscriber {
            subscriber,
            listener,
            _services: services,
            name: cfg.status_service.clone(),
        })
    }

    /// The newest buffered status, without blocking.
    pub fn receive(&self) -> Result<Option<StatusPayload>, IpcError> {
        self.listener
            .try_wait(|_| {})
            .map_err(iox("listener try_wait", &self.name))?;
        let mut newest = None;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(iox("receive", &self.name))?
        {
            newest = Some(*sample);
        }
        Ok(newest)
    }

    /// Blocks until a status arrives or `timeout` passes; returns the newest.
    pub fn wait(&self, timeout: Duration) -> Result<Option<StatusPayload>, IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.receive()? {
                return Ok(Some(s));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.listener
                .timed_wait(|_| {}, left)
                .map_err(iox("listener timed_wait", &self.name))?;
        }
    }
}

/// The chunk service and its event service.
pub(super) fn chunk_services(cfg: &IpcConfig) -> Result<Services<ChunkPayload>, IpcError> {
    Services::open(
        cfg,
        &cfg.chunk_service,
        &cfg.chunk_event,
        cfg.chunk_history,
        cfg.subscriber_buffer,
    )
}

/// The status service and its event service.
fn status_services(cfg: &IpcConfig) -> Result<Services<StatusPayload>, IpcError> {
    Services::open(
        cfg,
        &cfg.status_service,
        &cfg.status_event,
        cfg.status_history,
        cfg.status_buffer,
    )
}
