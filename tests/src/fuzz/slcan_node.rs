//! Any bytes as the serial input of the firmware node on its SLCAN adapter
//! (`firmware::slcan` under `firmware::node`), as the Cortex-M4 node image runs it: nothing
//! panics, every refused line is answered with one BEL, and the node keeps polling.

use std::cell::Cell;
use std::collections::VecDeque;

use embedded_hal_nb::serial::{ErrorKind, ErrorType, Read, Write};
use neurocan_firmware::node::{Clock, Node, NodeConfig};
use neurocan_firmware::slcan::SlcanAdapter;
use neurocan_shared::can::slcan::BEL;
use neurocan_shared::can::NodeId;

/// Input from the fuzzer; output counted.
#[derive(Default)]
struct Port {
    input: VecDeque<u8>,
    bels: u32,
}

impl ErrorType for Port {
    type Error = ErrorKind;
}

impl Read<u8> for Port {
    fn read(&mut self) -> nb::Result<u8, ErrorKind> {
        self.input.pop_front().ok_or(nb::Error::WouldBlock)
    }
}

impl Write<u8> for Port {
    fn write(&mut self, byte: u8) -> nb::Result<(), ErrorKind> {
        self.bels += u32::from(byte == BEL);
        Ok(())
    }

    fn flush(&mut self) -> nb::Result<(), ErrorKind> {
        Ok(())
    }
}

/// A clock that moves 1 ms per read, so the node's timers run too.
#[derive(Default)]
struct Ticking(Cell<u64>);

impl Clock for Ticking {
    fn now_us(&self) -> u64 {
        let now = self.0.get();
        self.0.set(now + 1_000);
        now
    }
}

/// One input (see the module doc); panics where an invariant does not hold.
pub fn run(data: &[u8]) {
    let Some(id) = NodeId::new(1) else { return };
    let port = Port {
        input: data.iter().copied().collect(),
        bels: 0,
    };
    let Ok(mut node) = Node::<_, _, 2048>::new(
        SlcanAdapter::<Port, 4096>::new(port, 1),
        Ticking::default(),
        NodeConfig::new(id),
    ) else {
        return;
    };
    // Every poll reads at least one byte while there are any, so this ends.
    for _ in 0..=data.len() {
        node.poll();
        if node.can_mut().serial_mut().input.is_empty() {
            break;
        }
    }
    let stats = node.can_mut().stats();
    let bels = node.can_mut().serial_mut().bels;
    assert_eq!(stats.answers_dropped, 0);
    assert_eq!(bels, stats.lines_refused);
}
