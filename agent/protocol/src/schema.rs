//! JSON Schemas of every message, generated from the Rust types. `schemas/` at the repository
//! root holds them as files (a test fails when they drift from the types; `agent schemas
//! --write` regenerates them), so a client in any language can validate what it receives.

use crate::keys::Topic;
use crate::{CommandReply, CommandRequest, DetectionMsg, EffortBatch, Event, PlanMsg, Status};
use schemars::{schema_for, Schema};

/// One schema file.
pub struct SchemaFile {
    /// File name in `schemas/`.
    pub file_name: &'static str,
    /// Where the message travels.
    pub topic: Topic,
    /// What travels there: published samples, a query's payload, or a query's reply.
    pub role: &'static str,
    /// The JSON Schema (draft 2020-12) of the message.
    pub schema: Schema,
}

impl SchemaFile {
    /// The file's exact text: pretty JSON with a final newline, so diffs stay readable.
    pub fn render(&self) -> String {
        let mut s = serde_json::to_string_pretty(&self.schema).unwrap_or_else(|_| "{}".to_string());
        s.push('\n');
        s
    }
}

/// Every schema file `schemas/` holds, one per message type.
pub fn all() -> Vec<SchemaFile> {
    vec![
        SchemaFile {
            file_name: "status.schema.json",
            topic: Topic::Status,
            role: "sample and query reply",
            schema: schema_for!(Status),
        },
        SchemaFile {
            file_name: "detection.schema.json",
            topic: Topic::Detections,
            role: "sample",
            schema: schema_for!(DetectionMsg),
        },
        SchemaFile {
            file_name: "plan.schema.json",
            topic: Topic::Plans,
            role: "sample; also the plan query's reply",
            schema: schema_for!(PlanMsg),
        },
        SchemaFile {
            file_name: "efforts.schema.json",
            topic: Topic::Efforts,
            role: "sample",
            schema: schema_for!(EffortBatch),
        },
        SchemaFile { file_name: "event.schema.json", topic: Topic::Events, role: "sample", schema: schema_for!(Event) },
        SchemaFile {
            file_name: "command_request.schema.json",
            topic: Topic::Command,
            role: "query payload",
            schema: schema_for!(CommandRequest),
        },
        SchemaFile {
            file_name: "command_reply.schema.json",
            topic: Topic::Command,
            role: "query reply (also error replies of every queryable)",
            schema: schema_for!(CommandReply),
        },
    ]
}
