//! The wire layout of a distributed flight (SPEC §1 (b), §8), defined once: every message
//! kind with its code, topic and the named fields of its body, and the header. The Python
//! middleware (`amtc.distributed.wire`) reads this table through `amtc._core` and encodes
//! and decodes bytes by it; it defines no offsets of its own. `docs/distributed.md`
//! describes the format.

use crate::flight::{AcmUpdateMsg, StatusMsg, TaskMsg};
use crate::state::{NU, NX};

/// Version byte of the header.
pub const WIRE_VERSION: u8 = 1;
/// Magic bytes at the start of every message.
pub const WIRE_MAGIC: &[u8; 4] = b"AMTC";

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
];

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
}
