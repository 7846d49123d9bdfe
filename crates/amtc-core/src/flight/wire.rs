//! The wire layout of a distributed flight (SPEC §1 (b), §8), defined once: every message
//! kind with its code, topic and the named fields of its body, and the header. The Python
//! middleware (`amtc.distributed.wire`) reads this table through `amtc._core` and encodes
//! and decodes bytes by it; it defines no offsets of its own. `docs/distributed.md`
//! describes the format.

use crate::flight::{AcmUpdateMsg, LinkMsg, StatusMsg, TaskMsg};
use crate::state::{NU, NX};

/// Version byte of the header.
pub const WIRE_VERSION: u8 = 1;
/// Magic bytes at the start of every message.
pub const WIRE_MAGIC: &[u8; 4] = b"AMTC";

/// One field of the message header: `len` bytes from byte `offset`, of type `ty`
/// (`bytes`, `u8`, `u16`, `u64` or `f64`, little-endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeaderField {
    /// Field name.
    pub name: &'static str,
    /// First byte.
    pub offset: usize,
    /// Bytes.
    pub len: usize,
    /// Type of the value.
    pub ty: &'static str,
}

const fn hf(name: &'static str, offset: usize, len: usize, ty: &'static str) -> HeaderField {
    HeaderField {
        name,
        offset,
        len,
        ty,
    }
}

/// The header every message starts with, field by field (little-endian, no padding).
pub const WIRE_HEADER: &[HeaderField] = &[
    hf("magic", 0, 4, "bytes"),
    hf("version", 4, 1, "u8"),
    hf("kind", 5, 1, "u8"),
    hf("seq", 6, 8, "u64"),
    hf("t_s", 14, 8, "f64"),
    hf("n", 22, 2, "u16"),
];

/// Size of the header, bytes; the body (`n` f64 values, or `n` bytes of JSON) follows.
pub const WIRE_HEADER_SIZE: usize = 24;

/// A decoded header.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Header {
    /// The kind byte.
    pub kind: u8,
    /// Sequence number.
    pub seq: u64,
    /// Simulated time the value belongs to, s.
    pub t_s: f64,
    /// Body length (values, or bytes for a text body).
    pub n: u16,
}

impl Header {
    /// The header's bytes (magic and version included).
    pub fn encode(&self) -> [u8; WIRE_HEADER_SIZE] {
        let mut b = [0u8; WIRE_HEADER_SIZE];
        b[0..4].copy_from_slice(WIRE_MAGIC);
        b[4] = WIRE_VERSION;
        b[5] = self.kind;
        b[6..14].copy_from_slice(&self.seq.to_le_bytes());
        b[14..22].copy_from_slice(&self.t_s.to_le_bytes());
        b[22..24].copy_from_slice(&self.n.to_le_bytes());
        b
    }
}

/// The adaptation's `status` port value by value, in the port's order
/// (`AdaptationMechanism`'s output `status`), and whether the value is NaN outside a
/// transition with adaptation: such a value travels as `has_<name>` and the value (0 when
/// absent) in [`ADAPT_STATUS_FIELDS`].
pub const ADAPT_STATUS_PORT: &[(&str, bool)] = &[
    ("apm_error", true),
    ("control_on", false),
    ("plant_on", false),
    ("frozen", false),
    ("acm_updates", false),
    ("apm_updates", false),
    ("frozen_events", false),
    ("alpha_target", true),
];

fn field_of(fields: &[WireField], name: &str) -> usize {
    fields
        .iter()
        .find(|f| f.name == name)
        .map_or(usize::MAX, |f| f.offset)
}

/// The adaptation's `status` port as its wire body (finite: a NaN-able value becomes a
/// flag and 0). `port` has [`ADAPT_STATUS_PORT`]'s length, `body` [`ADAPT_STATUS_FIELDS`]'s;
/// false (nothing written) otherwise.
pub fn adapt_status_to_wire(port: &[f64], body: &mut [f64]) -> bool {
    if port.len() != ADAPT_STATUS_PORT.len() || body.len() != ADAPT_STATUS_FIELDS.len() {
        return false;
    }
    body.fill(0.0);
    for (&(name, optional), &v) in ADAPT_STATUS_PORT.iter().zip(port) {
        let i = field_of(ADAPT_STATUS_FIELDS, name);
        if optional {
            let has = field_of(ADAPT_STATUS_FIELDS, &format!("has_{name}"));
            body[has] = if v.is_finite() { 1.0 } else { 0.0 };
            body[i] = if v.is_finite() { v } else { 0.0 };
        } else {
            body[i] = v;
        }
    }
    true
}

/// Inverse of [`adapt_status_to_wire`]: the port's values, NaN where the flag is off.
pub fn adapt_status_from_wire(body: &[f64], port: &mut [f64]) -> bool {
    if port.len() != ADAPT_STATUS_PORT.len() || body.len() != ADAPT_STATUS_FIELDS.len() {
        return false;
    }
    for (&(name, optional), out) in ADAPT_STATUS_PORT.iter().zip(port.iter_mut()) {
        let v = body[field_of(ADAPT_STATUS_FIELDS, name)];
        *out = if optional && body[field_of(ADAPT_STATUS_FIELDS, &format!("has_{name}"))] <= 0.5 {
            f64::NAN
        } else {
            v
        };
    }
    true
}

/// The controller's `mode` port `[code, α]` (α NaN outside a transition) as the MODE
/// body `[code, has_alpha, alpha]` (finite).
pub fn mode_to_wire(mode: &[f64]) -> [f64; 3] {
    let code = mode.first().copied().unwrap_or(0.0);
    let alpha = mode.get(1).copied().unwrap_or(f64::NAN);
    if alpha.is_finite() {
        [code, 1.0, alpha]
    } else {
        [code, 0.0, 0.0]
    }
}

/// Inverse of [`mode_to_wire`]: `[code, α]`.
pub fn mode_from_wire(body: &[f64]) -> [f64; 2] {
    let code = body.first().copied().unwrap_or(0.0);
    let has = body.get(1).copied().unwrap_or(0.0);
    let alpha = body.get(2).copied().unwrap_or(0.0);
    [code, if has > 0.5 { alpha } else { f64::NAN }]
}

/// One named field of a message body: `len` values from `offset`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WireField {
    /// Field name.
    pub name: &'static str,
    /// First value.
    pub offset: usize,
    /// Number of values.
    pub len: usize,
}

/// One message kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WireKind {
    /// Name (`STATE`, `SETPOINT`, …).
    pub name: &'static str,
    /// The header's kind byte.
    pub code: u8,
    /// Last key segment (`amtc/<vehicle>/<topic>`).
    pub topic: &'static str,
    /// Body length in values; 0 for a text (JSON) body or a variable one (see `variable`).
    pub size: usize,
    /// The body length is the flight's (a multiple of 13: the preview).
    pub variable: bool,
    /// The body is UTF-8 JSON (commands, acknowledgements).
    pub text: bool,
    /// The named fields of the body.
    pub fields: &'static [WireField],
}

const fn f(name: &'static str, offset: usize, len: usize) -> WireField {
    WireField { name, offset, len }
}

/// Fields of a heartbeat body.
pub const HEARTBEAT_FIELDS: &[WireField] = &[
    f("incarnation", 0, 1),
    f("t_s", 1, 1),
    f("done", 2, 1),
    f("faulted", 3, 1),
    f("dropped", 4, 1),
    f("total", 5, 1),
    f("succeeded", 6, 1),
    f("failed", 7, 1),
    f("preempted", 8, 1),
    f("peers", 9, 1),
];

/// Fields of the adaptation's status on the wire (the port's two "NaN outside a
/// transition" values travel as a flag and a value).
pub const ADAPT_STATUS_FIELDS: &[WireField] = &[
    f("has_apm_error", 0, 1),
    f("apm_error", 1, 1),
    f("control_on", 2, 1),
    f("plant_on", 3, 1),
    f("frozen", 4, 1),
    f("acm_updates", 5, 1),
    f("apm_updates", 6, 1),
    f("frozen_events", 7, 1),
    f("has_alpha_target", 8, 1),
    f("alpha_target", 9, 1),
];

/// Every message kind of the wire.
pub const WIRE_KINDS: &[WireKind] = &[
    WireKind {
        name: "STATE",
        code: 1,
        topic: "state",
        size: NX,
        variable: false,
        text: false,
        fields: &[f("x", 0, NX)],
    },
    WireKind {
        name: "SETPOINT",
        code: 2,
        topic: "setpoint",
        size: NX + 1,
        variable: false,
        text: false,
        fields: &[f("x_d", 0, NX), f("task_id", NX, 1)],
    },
    WireKind {
        name: "TASK",
        code: 3,
        topic: "task",
        size: TaskMsg::SIZE,
        variable: false,
        text: false,
        fields: &[
            f("seq", 0, 1),
            f("task_id", 1, 1),
            f("body", 0, TaskMsg::SIZE),
        ],
    },
    WireKind {
        name: "TASK_STATUS",
        code: 4,
        topic: "task_status",
        size: StatusMsg::SIZE,
        variable: false,
        text: false,
        fields: &[
            f("seq", 0, 1),
            f("task_id", 1, 1),
            f("body", 0, StatusMsg::SIZE),
        ],
    },
    WireKind {
        name: "U",
        code: 5,
        topic: "u",
        size: NU + 1,
        variable: false,
        text: false,
        fields: &[f("u", 0, NU), f("state_seq", NU, 1)],
    },
    WireKind {
        name: "MODE",
        code: 6,
        topic: "mode",
        size: 3,
        variable: false,
        text: false,
        fields: &[f("code", 0, 1), f("has_alpha", 1, 1), f("alpha", 2, 1)],
    },
    WireKind {
        name: "COMMAND",
        code: 7,
        topic: "command",
        size: 0,
        variable: false,
        text: true,
        fields: &[],
    },
    WireKind {
        name: "SUPERVISOR",
        code: 14,
        topic: "supervisor",
        size: 0,
        variable: false,
        text: true,
        fields: &[],
    },
    WireKind {
        name: "ACK",
        code: 8,
        topic: "ack",
        size: 0,
        variable: false,
        text: true,
        fields: &[],
    },
    WireKind {
        name: "HEARTBEAT",
        code: 9,
        topic: "heartbeat",
        size: HEARTBEAT_FIELDS.len(),
        variable: false,
        text: false,
        fields: HEARTBEAT_FIELDS,
    },
    WireKind {
        name: "APPLIED_U",
        code: 10,
        topic: "applied_u",
        size: NU,
        variable: false,
        text: false,
        fields: &[f("u", 0, NU)],
    },
    WireKind {
        name: "PREVIEW",
        code: 11,
        topic: "preview",
        size: 0,
        variable: true,
        text: false,
        fields: &[],
    },
    WireKind {
        name: "ACM_UPDATE",
        code: 12,
        topic: "acm_update",
        size: AcmUpdateMsg::SIZE,
        variable: false,
        text: false,
        fields: &[f("seq", 0, 1), f("body", 0, AcmUpdateMsg::SIZE)],
    },
    WireKind {
        name: "ADAPT_STATUS",
        code: 13,
        topic: "adaptation_status",
        size: ADAPT_STATUS_FIELDS.len(),
        variable: false,
        text: false,
        fields: ADAPT_STATUS_FIELDS,
    },
    WireKind {
        name: "LINK",
        code: 15,
        topic: "link",
        size: LinkMsg::SIZE,
        variable: false,
        text: false,
        fields: &[f("phase", 0, 1), f("engagements", 1, 1), f("x_d", 2, NX)],
    },
];

/// Roles on the bus besides the flight's components (`docs/distributed.md`, Security):
/// the supervisor (start, stop, and the flight's scheduled commands), a commander
/// (`amtc cmd`) and a monitor (read only).
pub const BUS_ROLES: [&str; 3] = ["supervisor", "commander", "monitor"];

/// Who may publish a kind (the access control of a distributed flight): the box whose
/// output it carries ([`crate::flight::OUTPUT_WIRE_KINDS`]); commands the commander and
/// the supervisor; the supervisor's `start`/`stop` the supervisor; acknowledgements every
/// component; a heartbeat `heartbeat/<c>` only `c` (`"<own>"`).
pub fn wire_publishers(kind: &str) -> Vec<&'static str> {
    match kind {
        "COMMAND" => vec!["commander", "supervisor"],
        "SUPERVISOR" => vec!["supervisor"],
        "ACK" => {
            let mut v: Vec<&'static str> = crate::flight::COMPONENTS.to_vec();
            v.push(crate::flight::ADAPTATION);
            v
        }
        "HEARTBEAT" => vec!["<own>"],
        _ => crate::flight::OUTPUT_WIRE_KINDS
            .iter()
            .filter(|(_, k)| *k == kind)
            .filter_map(|(out, _)| out.split('.').next())
            .collect(),
    }
}

/// The wire kind of a name.
pub fn wire_kind(name: &str) -> Option<&'static WireKind> {
    WIRE_KINDS.iter().find(|k| k.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_are_unique_and_fields_fit_their_body() {
        for (i, a) in WIRE_KINDS.iter().enumerate() {
            for b in &WIRE_KINDS[i + 1..] {
                assert!(
                    a.code != b.code && a.name != b.name && a.topic != b.topic,
                    "{} / {}",
                    a.name,
                    b.name
                );
            }
            for fld in a.fields {
                assert!(
                    fld.offset + fld.len <= a.size,
                    "{}.{} outside the body",
                    a.name,
                    fld.name
                );
            }
        }
        assert_eq!(wire_kind("SETPOINT").map(|k| k.size), Some(NX + 1));
    }

    #[test]
    fn every_kind_has_a_publisher() {
        for k in WIRE_KINDS {
            assert!(!wire_publishers(k.name).is_empty(), "{}", k.name);
        }
        assert_eq!(wire_publishers("U"), vec!["controller"]);
        assert_eq!(wire_publishers("STATE"), vec!["vehicle"]);
    }

    #[test]
    fn the_header_is_contiguous_and_encodes_at_its_offsets() {
        let mut at = 0;
        for fld in WIRE_HEADER {
            assert_eq!(fld.offset, at, "{}", fld.name);
            at += fld.len;
        }
        assert_eq!(at, WIRE_HEADER_SIZE);
        let h = Header {
            kind: 5,
            seq: 0x0102_0304_0506_0708,
            t_s: 1.25,
            n: 6,
        };
        let b = h.encode();
        let field = |n: &str| WIRE_HEADER.iter().find(|f| f.name == n).unwrap();
        assert_eq!(&b[..4], WIRE_MAGIC);
        assert_eq!(b[field("kind").offset], 5);
        let s = field("seq");
        assert_eq!(
            u64::from_le_bytes(b[s.offset..s.offset + 8].try_into().unwrap()),
            h.seq
        );
        let t = field("t_s");
        assert_eq!(
            f64::from_le_bytes(b[t.offset..t.offset + 8].try_into().unwrap()),
            1.25
        );
    }

    #[test]
    fn adaptation_status_round_trips_with_nan_as_flags() {
        use crate::adaptation::ADAPT_STATUS_SIZE;
        assert_eq!(ADAPT_STATUS_PORT.len(), ADAPT_STATUS_SIZE);
        let port = [f64::NAN, 1.0, 0.0, 1.0, 7.0, 9.0, 2.0, 0.25];
        let mut body = [0.0; 10];
        assert!(adapt_status_to_wire(&port, &mut body));
        assert!(body.iter().all(|v| v.is_finite()));
        assert_eq!(body[field_of(ADAPT_STATUS_FIELDS, "has_apm_error")], 0.0);
        assert_eq!(body[field_of(ADAPT_STATUS_FIELDS, "acm_updates")], 7.0);
        let mut back = [0.0; 8];
        assert!(adapt_status_from_wire(&body, &mut back));
        assert!(back[0].is_nan());
        assert_eq!(&back[1..], &port[1..]);
        assert!(!adapt_status_to_wire(&port[..7], &mut body));
        assert_eq!(mode_from_wire(&mode_to_wire(&[3.0, 0.5])), [3.0, 0.5]);
        let m = mode_from_wire(&mode_to_wire(&[2.0, f64::NAN]));
        assert!(m[0] == 2.0 && m[1].is_nan());
    }
}
