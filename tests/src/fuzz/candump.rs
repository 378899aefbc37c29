//! Any bytes as a candump log (`host::can::log::parse`, what `check-log` and the recorded-data
//! reader use): nothing panics, and every line that parses writes back (`format_line`) to a
//! line that parses to the same identifier and data bytes.

use std::time::Duration;

use neurocan_host::can::log;

/// One input (see the module doc); panics where an invariant does not hold.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(lines) = log::parse(text) else {
        return;
    };
    for line in lines {
        assert!(line.id <= 0x7FF && line.data.len() <= 8);
        let frame = line.frame().expect("a parsed line is a frame");
        let time = Duration::from_secs_f64(line.time.min(1e9));
        let text = log::format_line(time, "can0", &frame);
        let again = log::parse(&text).expect("a written line parses");
        assert_eq!(again.len(), 1);
        assert_eq!((again[0].id, &again[0].data), (line.id, &line.data));
    }
}
