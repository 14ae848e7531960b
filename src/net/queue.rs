//! A bounded queue that drops its oldest item when full (and counts what it dropped): between a
//! network callback, which must never block, and the stage that consumes it.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

pub struct DropQueue<T> {
    state: Mutex<State<T>>,
    ready: Condvar,
    capacity: usize,
}

struct State<T> {
    items: VecDeque<T>,
    dropped: usize,
    closed: bool,
}

/// What [`DropQueue::pop_until`] found.
pub enum Pop<T> {
    Item(T),
    /// Nothing came before the deadline.
    Timeout,
    /// Closed and empty.
    Closed,
}

impl<T> DropQueue<T> {
    pub fn new(capacity: usize) -> DropQueue<T> {
        DropQueue {
            state: Mutex::new(State {
                items: VecDeque::new(),
                dropped: 0,
                closed: false,
            }),
            ready: Condvar::new(),
            capacity: capacity.max(1),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State<T>> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Adds `item`; returns the oldest item when it had to make room for it.
    pub fn push(&self, item: T) -> Option<T> {
        let mut s = self.lock();
        let dropped = if s.items.len() >= self.capacity {
            s.dropped += 1;
            s.items.pop_front()
        } else {
            None
        };
        s.items.push_back(item);
        self.ready.notify_one();
        dropped
    }

    /// The oldest item, waiting until `deadline` at most.
    pub fn pop_until(&self, deadline: Instant) -> Pop<T> {
        let mut s = self.lock();
        loop {
            if let Some(v) = s.items.pop_front() {
                return Pop::Item(v);
            }
            if s.closed {
                return Pop::Closed;
            }
            let now = Instant::now();
            if now >= deadline {
                return Pop::Timeout;
            }
            s = self.ready.wait_timeout(s, deadline - now).unwrap_or_else(|e| e.into_inner()).0;
        }
    }

    /// The oldest item, waiting up to `timeout`.
    pub fn pop_timeout(&self, timeout: Duration) -> Pop<T> {
        self.pop_until(Instant::now() + timeout)
    }

    /// After this, pops return what is left, then [`Pop::Closed`].
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    /// Items dropped so far to make room.
    pub fn dropped(&self) -> usize {
        self.lock().dropped
    }

    pub fn len(&self) -> usize {
        self.lock().items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
