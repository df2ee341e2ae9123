//! The in-memory transport: a run's topics as queues inside one process, one thread. Same ordering as
//! iceoryx2 with the run's QoS (no history: a sample sent before a subscriber exists is not delivered to
//! it; a full subscriber loses its oldest sample), no shared memory, no processes. Doorbells ring nobody
//! and waits return at once: whoever drives the nodes decides who runs next. Its clock counts instead of
//! reading CLOCK_MONOTONIC: in-process runs are lockstep, where no decision reads the clock, so the stamps
//! keep their order and lose their meaning, and a sweep point runs without a clock_gettime per stamp.

use super::transport::{Bell, Connect, Doorbell, Inbox, Outbox, Payload, Transport};
use crate::protocol::Error;
use std::any::Any;
use std::cell::RefCell;
use std::collections::{HashMap, VecDeque};
use std::rc::Rc;
use std::time::Duration;

type Queue<P> = Rc<RefCell<VecDeque<P>>>;

/// One topic: the queues of its subscribers.
struct Topic<P> {
    subscribers: Vec<(Queue<P>, usize)>,
}

/// The topics of one in-process run. Clone it to hand the same bus to several nodes.
#[derive(Clone, Default)]
pub struct Memory {
    topics: Rc<RefCell<HashMap<String, Rc<dyn Any>>>>,
}

impl Memory {
    pub fn new() -> Self {
        Self::default()
    }

    fn topic<P: Payload>(&self, name: &str) -> Result<Rc<RefCell<Topic<P>>>, Error> {
        let mut topics = self.topics.borrow_mut();
        let entry = topics.entry(name.to_owned()).or_insert_with(|| {
            Rc::new(RefCell::new(Topic::<P> {
                subscribers: Vec::new(),
            }))
        });
        Rc::clone(entry)
            .downcast::<RefCell<Topic<P>>>()
            .map_err(|_| {
                format!(
                    "topic {name:?} exists with another payload type than {}",
                    core::any::type_name::<P>()
                )
                .into()
            })
    }
}

pub struct MemoryPublisher<P> {
    topic: Rc<RefCell<Topic<P>>>,
}

pub struct MemorySubscriber<P> {
    queue: Queue<P>,
}

pub struct Silent;

impl Transport for Memory {
    type Out<P: Payload> = MemoryPublisher<P>;
    type In<P: Payload> = MemorySubscriber<P>;
    type Ring = Silent;
    type Wait = Silent;
    fn publisher<P: Payload>(&self, topic: &str) -> Result<Self::Out<P>, Error> {
        Ok(MemoryPublisher {
            topic: self.topic(topic)?,
        })
    }
    fn subscriber<P: Payload>(&self, topic: &str, buffer: usize) -> Result<Self::In<P>, Error> {
        let queue = Rc::new(RefCell::new(VecDeque::with_capacity(buffer)));
        self.topic::<P>(topic)?
            .borrow_mut()
            .subscribers
            .push((Rc::clone(&queue), buffer.max(1)));
        Ok(MemorySubscriber { queue })
    }
    fn notifier(&self, _event: &str) -> Result<Self::Ring, Error> {
        Ok(Silent)
    }
    fn listener(&self, _event: &str) -> Result<Self::Wait, Error> {
        Ok(Silent)
    }
    fn now_ns() -> u64 {
        thread_local! {
            static CLOCK: std::cell::Cell<u64> = const { std::cell::Cell::new(1) };
        }
        CLOCK.with(|c| {
            let now = c.get();
            c.set(now + 1);
            now
        })
    }
}

impl<P: Payload> Outbox<P> for MemoryPublisher<P> {
    fn send(&self, value: P) -> Result<(), Error> {
        for (queue, capacity) in &self.topic.borrow().subscribers {
            let mut queue = queue.borrow_mut();
            if queue.len() == *capacity {
                queue.pop_front();
            }
            queue.push_back(value);
        }
        Ok(())
    }
}

impl<P: Payload> Inbox<P> for MemorySubscriber<P> {
    fn receive(&self) -> Result<Option<P>, Error> {
        Ok(self.queue.borrow_mut().pop_front())
    }
}

impl Doorbell for Silent {
    fn ring(&self) -> Result<(), Error> {
        Ok(())
    }
}

impl Bell for Silent {
    fn wait(&self, _timeout: Duration) -> Result<(), Error> {
        Ok(())
    }
}

impl<P> Connect for MemoryPublisher<P> {
    fn connect_now(&self) -> Result<(), Error> {
        Ok(())
    }
}

impl<P> Connect for MemorySubscriber<P> {
    fn connect_now(&self) -> Result<(), Error> {
        Ok(())
    }
}

impl Connect for Silent {
    fn connect_now(&self) -> Result<(), Error> {
        Ok(())
    }
}
