//! SLCAN, the LAWICEL serial-line CAN protocol: CAN frames and adapter commands as lines of
//! ASCII, the framing Linux's `slcan` line discipline and can-utils' `slcand` speak.
//!
//! # Lines
//!
//! Every command and every frame is one line ending in `\r`. The host sends commands to the
//! adapter; the adapter answers each with `\r` (done) or `\a` (BEL: refused) and sends the
//! frames it receives from the bus as lines of the same shape the host transmits:
//!
//! | line | meaning | adapter's answer |
//! |---|---|---|
//! | `O` | open the channel | `\r` |
//! | `C` | close the channel | `\r` |
//! | `S0` … `S8` | bit rate 10 k, 20 k, 50 k, 100 k, 125 k, 250 k, 500 k, 800 k, 1 M | `\r` |
//! | `sXXYY` | SJA1000 bit timing registers BTR0, BTR1 | `\r` |
//! | `F` | read the status flags | `Fxx\r` |
//! | `V` | hardware and software version | `Vhhss\r` |
//! | `N` | serial number | `Nxxxx\r` |
//! | `tIIIL…` | 11-bit data frame: id (3 hex), DLC (`0`–`8`), 2·DLC hex data digits | `z\r` |
//! | `TIIIIIIIIL…` | 29-bit data frame: id (8 hex), DLC, data | `Z\r` |
//! | `rIIIL`, `RIIIIIIIIL` | remote frames: id and DLC, no data | `z\r`, `Z\r` |
//!
//! Hex digits are read in either case and written in upper case (as the kernel writes
//! them). `\n` is ignored wherever it appears, and an empty line is no command (so a tty
//! that echoes the adapter's `\r` back cannot start an exchange of answers).
//!
//! # Contract
//!
//! [`LineReader::push`] and [`parse`] never panic, whatever the bytes: a line is at most
//! [`MAX_LINE`] bytes (longer ones are reported once, at their `\r`, as
//! [`SlcanError::LineTooLong`]), and every malformed line is an [`SlcanError`] that says what
//! is wrong and where. A line that parses is exactly the text [`encode_frame`] writes for the
//! frame (up to the case of its hex digits): a frame line with one byte left out never
//! parses (its length no longer matches its DLC), so a dropped byte on the serial line loses
//! that frame instead of changing it.

use core::fmt;

use embedded_can::{ExtendedId, Frame, Id, StandardId};

/// Longest line without its `\r`: an extended data frame with eight data bytes.
pub const MAX_LINE: usize = 1 + EXTENDED_ID_DIGITS + 1 + 2 * MAX_DLC;
/// Longest line the adapter writes, `\r` included.
pub const MAX_ENCODED: usize = MAX_LINE + 1;
/// The line terminator.
pub const CR: u8 = b'\r';
/// The refusal: BEL.
pub const BEL: u8 = 0x07;

const STANDARD_ID_DIGITS: usize = 3;
const EXTENDED_ID_DIGITS: usize = 8;
const MAX_DLC: usize = 8;

/// One encoded line, `\r` included.
pub type Encoded = heapless::Vec<u8, MAX_ENCODED>;

/// The nine bit rates of the `S` command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Bitrate {
    /// `S0`: 10 kbit/s.
    Kbit10,
    /// `S1`: 20 kbit/s.
    Kbit20,
    /// `S2`: 50 kbit/s.
    Kbit50,
    /// `S3`: 100 kbit/s.
    Kbit100,
    /// `S4`: 125 kbit/s.
    Kbit125,
    /// `S5`: 250 kbit/s.
    Kbit250,
    /// `S6`: 500 kbit/s.
    Kbit500,
    /// `S7`: 800 kbit/s.
    Kbit800,
    /// `S8`: 1 Mbit/s.
    Mbit1,
}

impl Bitrate {
    /// Every rate, in the order of their codes.
    pub const ALL: [Bitrate; 9] = [
        Self::Kbit10,
        Self::Kbit20,
        Self::Kbit50,
        Self::Kbit100,
        Self::Kbit125,
        Self::Kbit250,
        Self::Kbit500,
        Self::Kbit800,
        Self::Mbit1,
    ];

    /// The rate of code `code` (`0`–`8`), if any.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(usize::from(code)).copied()
    }

    /// The digit of the `S` command.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// Bits per second.
    pub const fn bits_per_second(self) -> u32 {
        match self {
            Self::Kbit10 => 10_000,
            Self::Kbit20 => 20_000,
            Self::Kbit50 => 50_000,
            Self::Kbit100 => 100_000,
            Self::Kbit125 => 125_000,
            Self::Kbit250 => 250_000,
            Self::Kbit500 => 500_000,
            Self::Kbit800 => 800_000,
            Self::Mbit1 => 1_000_000,
        }
    }
}

/// One line from the host, parsed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command<F> {
    /// `O`: open the channel.
    Open,
    /// `C`: close the channel.
    Close,
    /// `Sn`: a standard bit rate.
    Bitrate(Bitrate),
    /// `sXXYY`: bit timing as the SJA1000's two registers.
    BitTiming {
        /// BTR0.
        btr0: u8,
        /// BTR1.
        btr1: u8,
    },
    /// `F`: read the status flags.
    StatusFlags,
    /// `V`: the version.
    Version,
    /// `N`: the serial number.
    SerialNumber,
    /// `t`, `T`, `r`, `R`: put this frame on the bus.
    Transmit(F),
}

/// Why a line is not valid SLCAN.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum SlcanError {
    /// The line is longer than any SLCAN line ([`MAX_LINE`] bytes before `\r`).
    LineTooLong,
    /// The first character is no command this codec knows.
    UnknownCommand {
        /// The character.
        command: u8,
    },
    /// The line's length is not the one its command (and DLC) call for.
    BadLength {
        /// The command character.
        command: u8,
        /// The length it calls for, without `\r`.
        expected: usize,
        /// The length it has.
        found: usize,
    },
    /// A character where a hex digit belongs.
    NotHex {
        /// Its position in the line (0: the command character).
        at: usize,
        /// The character.
        found: u8,
    },
    /// `S` with a digit outside `0`–`8`.
    BadBitrate {
        /// The character after `S`.
        found: u8,
    },
    /// The DLC character is not `0`–`8`.
    BadDlc {
        /// The character.
        found: u8,
    },
    /// An 11-bit id above 0x7FF or a 29-bit id above 0x1FFF_FFFF.
    IdOutOfRange {
        /// The id as written.
        id: u32,
    },
    /// The frame type refused the id or data.
    FrameRejected,
    /// A frame to encode has more than eight data bytes or a DLC above 8.
    TooMuchData {
        /// Its length or DLC.
        len: usize,
    },
}

impl fmt::Display for SlcanError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::LineTooLong => write!(f, "line longer than {MAX_LINE} characters"),
            Self::UnknownCommand { command } => {
                write!(f, "unknown command {:?}", char::from(*command))
            }
            Self::BadLength {
                command,
                expected,
                found,
            } => write!(
                f,
                "command {:?}: {found} characters, expected {expected}",
                char::from(*command)
            ),
            Self::NotHex { at, found } => write!(
                f,
                "character {at}: {:?} is not a hex digit",
                char::from(*found)
            ),
            Self::BadBitrate { found } => {
                write!(f, "bit rate {:?}: expected 0 to 8", char::from(*found))
            }
            Self::BadDlc { found } => write!(f, "DLC {:?}: expected 0 to 8", char::from(*found)),
            Self::IdOutOfRange { id } => write!(f, "identifier {id:#x} out of range"),
            Self::FrameRejected => write!(f, "the frame type refused the id or data"),
            Self::TooMuchData { len } => write!(f, "{len} data bytes: classic CAN has 8 at most"),
        }
    }
}

impl core::error::Error for SlcanError {}

/// Assembles lines from a byte stream, one byte at a time, in a fixed buffer.
#[derive(Clone, Debug)]
pub struct LineReader {
    buf: [u8; MAX_LINE],
    len: usize,
    overflow: bool,
}

impl Default for LineReader {
    fn default() -> Self {
        Self::new()
    }
}

impl LineReader {
    /// An empty reader.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_LINE],
            len: 0,
            overflow: false,
        }
    }

    /// Take one byte. Returns the line (without `\r`) when `byte` ends a non-empty line, or
    /// [`SlcanError::LineTooLong`] when the line it ends was too long; `None` otherwise.
    pub fn push(&mut self, byte: u8) -> Option<Result<&[u8], SlcanError>> {
        match byte {
            b'\n' => None,
            CR => {
                let (len, overflow) = (self.len, self.overflow);
                self.len = 0;
                self.overflow = false;
                if overflow {
                    Some(Err(SlcanError::LineTooLong))
                } else if len == 0 {
                    None
                } else {
                    self.buf.get(..len).map(Ok)
                }
            }
            _ => {
                match self.buf.get_mut(self.len) {
                    Some(slot) if !self.overflow => {
                        *slot = byte;
                        self.len += 1;
                    }
                    _ => self.overflow = true,
                }
                None
            }
        }
    }

    /// Bytes of the line so far (0 after a line ended).
    pub fn pending(&self) -> usize {
        self.len
    }
}

fn hex_value(byte: u8) -> Option<u8> {
    match byte {
        b'0'..=b'9' => Some(byte - b'0'),
        b'a'..=b'f' => Some(byte - b'a' + 10),
        b'A'..=b'F' => Some(byte - b'A' + 10),
        _ => None,
    }
}

/// The hex number in `line[from..from + digits]` (the caller has checked the length).
fn hex_number(line: &[u8], from: usize, digits: usize) -> Result<u32, SlcanError> {
    let mut value = 0u32;
    for at in from..from + digits {
        let found = line.get(at).copied().unwrap_or(0);
        let digit = hex_value(found).ok_or(SlcanError::NotHex { at, found })?;
        value = (value << 4) | u32::from(digit);
    }
    Ok(value)
}

fn expect_len(line: &[u8], command: u8, expected: usize) -> Result<(), SlcanError> {
    if line.len() == expected {
        Ok(())
    } else {
        Err(SlcanError::BadLength {
            command,
            expected,
            found: line.len(),
        })
    }
}

/// Parse one line (without its `\r`) from the host.
pub fn parse<F: Frame>(line: &[u8]) -> Result<Command<F>, SlcanError> {
    let Some(&command) = line.first() else {
        return Err(SlcanError::BadLength {
            command: 0,
            expected: 1,
            found: 0,
        });
    };
    if line.len() > MAX_LINE {
        return Err(SlcanError::LineTooLong);
    }
    let simple = |parsed: Command<F>| expect_len(line, command, 1).map(|()| parsed);
    match command {
        b'O' => simple(Command::Open),
        b'C' => simple(Command::Close),
        b'F' => simple(Command::StatusFlags),
        b'V' => simple(Command::Version),
        b'N' => simple(Command::SerialNumber),
        b'S' => {
            expect_len(line, command, 2)?;
            let found = line.get(1).copied().unwrap_or(0);
            found
                .checked_sub(b'0')
                .and_then(Bitrate::from_code)
                .map(Command::Bitrate)
                .ok_or(SlcanError::BadBitrate { found })
        }
        b's' => {
            expect_len(line, command, 5)?;
            let registers = hex_number(line, 1, 4)?;
            Ok(Command::BitTiming {
                btr0: (registers >> 8) as u8,
                btr1: registers as u8,
            })
        }
        b't' | b'T' | b'r' | b'R' => parse_frame(line, command).map(Command::Transmit),
        _ => Err(SlcanError::UnknownCommand { command }),
    }
}

fn parse_frame<F: Frame>(line: &[u8], command: u8) -> Result<F, SlcanError> {
    let extended = command.is_ascii_uppercase();
    let remote = command.eq_ignore_ascii_case(&b'r');
    let id_digits = if extended {
        EXTENDED_ID_DIGITS
    } else {
        STANDARD_ID_DIGITS
    };
    let dlc_at = 1 + id_digits;
    let Some(&dlc_char) = line.get(dlc_at) else {
        return Err(SlcanError::BadLength {
            command,
            expected: dlc_at + 1,
            found: line.len(),
        });
    };
    let dlc = match dlc_char {
        b'0'..=b'8' => usize::from(dlc_char - b'0'),
        found => return Err(SlcanError::BadDlc { found }),
    };
    let data_digits = if remote { 0 } else { 2 * dlc };
    expect_len(line, command, dlc_at + 1 + data_digits)?;
    let raw = hex_number(line, 1, id_digits)?;
    let id: Id = if extended {
        ExtendedId::new(raw)
            .ok_or(SlcanError::IdOutOfRange { id: raw })?
            .into()
    } else {
        u16::try_from(raw)
            .ok()
            .and_then(StandardId::new)
            .ok_or(SlcanError::IdOutOfRange { id: raw })?
            .into()
    };
    if remote {
        return F::new_remote(id, dlc).ok_or(SlcanError::FrameRejected);
    }
    let mut data = [0u8; MAX_DLC];
    for (k, byte) in data.iter_mut().take(dlc).enumerate() {
        *byte = hex_number(line, dlc_at + 1 + 2 * k, 2)? as u8;
    }
    F::new(id, data.get(..dlc).unwrap_or(&[])).ok_or(SlcanError::FrameRejected)
}

const HEX_UPPER: &[u8; 16] = b"0123456789ABCDEF";

/// Push the `digits` low hex digits of `value`, most significant first.
fn push_hex(out: &mut Encoded, value: u32, digits: usize) {
    for k in (0..digits).rev() {
        let nibble = ((value >> (4 * k)) & 0xF) as usize;
        // The callers size `out` for every digit they push, so this never drops one.
        let _ = out.push(HEX_UPPER.get(nibble).copied().unwrap_or(b'0'));
    }
}

/// The line (`\r` included) that carries `frame`.
pub fn encode_frame<F: Frame>(frame: &F) -> Result<Encoded, SlcanError> {
    let remote = frame.is_remote_frame();
    let len = if remote {
        frame.dlc()
    } else {
        frame.data().len()
    };
    if len > MAX_DLC {
        return Err(SlcanError::TooMuchData { len });
    }
    let mut out = Encoded::new();
    let (command, id, digits) = match frame.id() {
        Id::Standard(id) => (b't', u32::from(id.as_raw()), STANDARD_ID_DIGITS),
        Id::Extended(id) => (b'T', id.as_raw(), EXTENDED_ID_DIGITS),
    };
    let command = if remote {
        command - (b't' - b'r')
    } else {
        command
    };
    // At most MAX_ENCODED bytes are pushed below (checked by the length test above).
    let _ = out.push(command);
    push_hex(&mut out, id, digits);
    let _ = out.push(b'0' + len as u8);
    if !remote {
        for byte in frame.data() {
            push_hex(&mut out, u32::from(*byte), 2);
        }
    }
    let _ = out.push(CR);
    Ok(out)
}

/// The adapter's answer to one line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reply {
    /// `\r`: the command is done.
    Ok,
    /// `\a` (BEL): the line is refused.
    Refused,
    /// `z\r` or `Z\r`: the 11-bit (or 29-bit) frame is queued for the bus.
    Transmitted {
        /// The frame has a 29-bit id.
        extended: bool,
    },
    /// `Fxx\r`: the status flags.
    StatusFlags(u8),
    /// `Vhhss\r`: hardware and software version, two hex digits each.
    Version {
        /// Hardware version.
        hardware: u8,
        /// Software version.
        software: u8,
    },
    /// `Nxxxx\r`: the serial number as four hex digits.
    SerialNumber(u16),
}

impl Reply {
    /// The reply's bytes.
    pub fn encode(self) -> Encoded {
        let mut out = Encoded::new();
        // Every reply is at most six bytes: the pushes below cannot fail.
        match self {
            Self::Ok => {}
            Self::Refused => {
                let _ = out.push(BEL);
                return out;
            }
            Self::Transmitted { extended } => {
                let _ = out.push(if extended { b'Z' } else { b'z' });
            }
            Self::StatusFlags(flags) => {
                let _ = out.push(b'F');
                push_hex(&mut out, u32::from(flags), 2);
            }
            Self::Version { hardware, software } => {
                let _ = out.push(b'V');
                push_hex(&mut out, u32::from(hardware), 2);
                push_hex(&mut out, u32::from(software), 2);
            }
            Self::SerialNumber(number) => {
                let _ = out.push(b'N');
                push_hex(&mut out, u32::from(number), 4);
            }
        }
        let _ = out.push(CR);
        out
    }
}

#[cfg(test)]
mod tests;
