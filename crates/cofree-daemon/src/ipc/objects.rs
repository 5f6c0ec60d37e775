//! The held-object declarations (`objects_service`, `cofree/objects`): what each gripper
//! holds, as the VLA or its perception says. A declaration is state, not a stream: the
//! newest valid one stays in force until another replaces it. A subscriber that connects
//! after a declaration was sent gets the last one (history 1) at the publisher's next send
//! or [`ObjectsPublisher::update_connections`]; publishers re-send their declaration with
//! every chunk, so a restarted daemon knows it within one chunk period.

use cofree_wire::{Declaration, ObjectsPayload, ObjectsRejection};
use iceoryx2::port::update_connections::UpdateConnections;

use super::*;

/// Declarations a newly connected subscriber gets from before it connected.
pub const OBJECTS_HISTORY: usize = 1;
/// Declarations a subscriber buffers between two polls (the daemon polls every cycle).
pub const OBJECTS_BUFFER: usize = 4;

/// Running totals of the declarations taken.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObjectsStats {
    /// Declarations taken from the subscriber.
    pub received: u64,
    /// Valid ones (each replaced the one before).
    pub accepted: u64,
    /// Refused ones.
    pub rejected: u64,
}

/// What one poll took.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObjectsUpdate {
    /// The newest valid declaration taken, if any.
    pub accepted: Option<Declaration>,
    /// The newest refused one (its seq and why), if any.
    pub rejected: Option<(u64, ObjectsRejection)>,
    /// Whether the newest declaration taken was refused (the daemon then holds until a
    /// valid one arrives).
    pub last_rejected: bool,
}

/// The daemon's subscriber of held-object declarations (polled, never waited on).
pub struct ObjectsSubscriber {
    subscriber: Subscriber<Svc, ObjectsPayload, ()>,
    _service: ObjectsService,
    _node: Node<Svc>,
    name: String,
    last: Option<(u32, u64)>,
    stats: ObjectsStats,
}

/// The objects service's port factory.
type ObjectsService = ps_factory::PortFactory<Svc, ObjectsPayload, ()>;

/// The objects service (created with [`OBJECTS_HISTORY`] and [`OBJECTS_BUFFER`]) on a node
/// of its own.
fn objects_service(cfg: &IpcConfig) -> Result<(Node<Svc>, ObjectsService), IpcError> {
    cfg.validate()?;
    let node = node(cfg)?;
    let service = pubsub::<ObjectsPayload>(
        &node,
        cfg,
        &cfg.objects_service,
        OBJECTS_HISTORY,
        OBJECTS_BUFFER,
    )?;
    Ok((node, service))
}

impl ObjectsSubscriber {
    /// Opens (or creates) the objects service and connects.
    pub fn new(cfg: &IpcConfig) -> Result<ObjectsSubscriber, IpcError> {
        let (node, service) = objects_service(cfg)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(OBJECTS_BUFFER)
            .create()
            .map_err(iox("create subscriber", &cfg.objects_service))?;
        Ok(ObjectsSubscriber {
            subscriber,
            _service: service,
            _node: node,
            name: cfg.objects_service.clone(),
            last: None,
            stats: ObjectsStats::default(),
        })
    }

    /// Running totals.
    pub fn stats(&self) -> &ObjectsStats {
        &self.stats
    }

    /// Takes every buffered declaration without blocking (allocates nothing).
    pub fn poll(&mut self) -> Result<ObjectsUpdate, IpcError> {
        let mut up = ObjectsUpdate::default();
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(iox("receive", &self.name))?
        {
            self.stats.received += 1;
            let payload: &ObjectsPayload = &sample;
            match payload.validate(self.last) {
                Ok(d) => {
                    self.stats.accepted += 1;
                    self.last = Some((d.session, d.seq));
                    up.accepted = Some(d);
                    up.last_rejected = false;
                }
                Err(why) => {
                    self.stats.rejected += 1;
                    up.rejected = Some((payload.seq, why));
                    up.last_rejected = true;
                }
            }
        }
        Ok(up)
    }
}

/// A publisher of held-object declarations (tests and tools; the VLA uses
/// `cofree.vla.ObjectsPublisher` in Python).
pub struct ObjectsPublisher {
    publisher: Publisher<Svc, ObjectsPayload, ()>,
    _service: ObjectsService,
    _node: Node<Svc>,
    name: String,
}

impl ObjectsPublisher {
    /// Opens (or creates) the objects service.
    pub fn new(cfg: &IpcConfig) -> Result<ObjectsPublisher, IpcError> {
        let (node, service) = objects_service(cfg)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(iox("create publisher", &cfg.objects_service))?;
        Ok(ObjectsPublisher {
            publisher,
            _service: service,
            _node: node,
            name: cfg.objects_service.clone(),
        })
    }

    /// Connects subscribers that appeared since the last send and hands them the last
    /// declaration.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.publisher
            .update_connections()
            .map_err(iox("update connections", &self.name))
    }

    /// Sends a copy of `payload`; returns the subscribers reached.
    pub fn publish(&self, payload: &ObjectsPayload) -> Result<usize, IpcError> {
        self.publisher
            .send_copy(*payload)
            .map_err(iox("send", &self.name))
    }
}

#[cfg(test)]
mod tests {
    use cofree_wire::{OBJECT_SPHERE, OBJECTS_MAGIC, OBJECTS_VERSION};

    use super::*;

    fn declaration(seq: u64, radius: f32) -> ObjectsPayload {
        let mut p = ObjectsPayload::ZEROED;
        p.magic = OBJECTS_MAGIC;
        p.version = OBJECTS_VERSION;
        p.seq = seq;
        p.kind[0] = OBJECT_SPHERE;
        p.size[0][0] = radius;
        p
    }

    #[test]
    fn the_newest_valid_declaration_wins_and_a_late_subscriber_gets_the_last() {
        let cfg = IpcConfig::with_prefix(&format!("cofree-test-objects-{}", std::process::id()));
        let publisher = ObjectsPublisher::new(&cfg).unwrap();
        publisher.publish(&declaration(1, 0.02)).unwrap();
        // connected after the publish: history 1 hands it over
        let mut sub = ObjectsSubscriber::new(&cfg).unwrap();
        publisher.update_connections().unwrap();
        let up = sub.poll().unwrap();
        let d = up.accepted.unwrap();
        assert_eq!(d.seq, 1);
        assert!(!up.last_rejected);
        // a replayed seq and a bad radius are refused; the newest valid one wins
        publisher.publish(&declaration(3, 0.03)).unwrap();
        publisher.publish(&declaration(2, 0.03)).unwrap();
        let up = sub.poll().unwrap();
        assert_eq!(up.accepted.unwrap().seq, 3);
        assert_eq!(up.rejected.unwrap().1.code(), "replayed_seq");
        assert!(up.last_rejected);
        publisher.publish(&declaration(4, -1.0)).unwrap();
        let up = sub.poll().unwrap();
        assert!(up.accepted.is_none() && up.last_rejected);
        assert_eq!(up.rejected.unwrap().1.code(), "bad_geometry");
        assert_eq!(
            *sub.stats(),
            ObjectsStats {
                received: 4,
                accepted: 2,
                rejected: 2
            }
        );
        // nothing new: nothing taken
        assert_eq!(sub.poll().unwrap(), ObjectsUpdate::default());
    }
}
