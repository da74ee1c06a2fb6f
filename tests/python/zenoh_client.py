"""A legi client no one here wrote the library of: the official Python `eclipse-zenoh`.

Subscribes to one robot's topics and validates every message against the JSON Schemas in
schemas/ with `jsonschema`; queries its status and plan; sends commands (good and bad) and
validates every reply. Prints a JSON summary; exits 1 if anything failed to validate or a
command was not answered as the protocol says.

    python3 tests/python/zenoh_client.py --connect tcp/127.0.0.1:7447 --robot r1 --schemas schemas
"""

import argparse
import itertools
import json
import pathlib
import sys
import threading
import time

import jsonschema
import zenoh

TOPIC_SCHEMA = {
    "status": "status.schema.json",
    "detections": "detection.schema.json",
    "plans": "plan.schema.json",
    "efforts": "efforts.schema.json",
    "events": "event.schema.json",
}


def validator(schemas: pathlib.Path, name: str):
    schema = json.loads((schemas / name).read_text())
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--robot", required=True)
    ap.add_argument("--schemas", required=True, type=pathlib.Path)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()

    validators = {t: validator(args.schemas, f) for t, f in TOPIC_SCHEMA.items()}
    request_v = validator(args.schemas, "command_request.schema.json")
    reply_v = validator(args.schemas, "command_reply.schema.json")

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    session = zenoh.open(conf)

    lock = threading.Lock()
    seen = {t: 0 for t in TOPIC_SCHEMA}
    invalid = []

    def on_sample(sample):
        key = str(sample.key_expr)
        topic = key.split("/")[-1]
        v = validators.get(topic)
        if v is None:
            return
        try:
            msg = json.loads(sample.payload.to_bytes())
            v.validate(msg)
            assert msg["robot_id"] == args.robot, f"robot_id {msg['robot_id']} on {key}"
            with lock:
                seen[topic] += 1
        except Exception as e:  # noqa: BLE001 - every failure is reported, none hidden
            with lock:
                invalid.append({"key": key, "error": str(e)[:400]})

    sub = session.declare_subscriber(f"legi/{args.robot}/*", on_sample)

    deadline = time.time() + args.seconds
    alive = []
    while time.time() < deadline and not alive:
        alive = [str(r.ok.key_expr) for r in session.liveliness().get("legi/*/alive") if r.ok is not None]
        if not alive:
            time.sleep(0.2)

    def query(key, payload=None):
        replies = list(session.get(key, payload=payload, timeout=5.0))
        if not replies:
            return None, None
        r = replies[0]
        if r.ok is not None:
            return True, json.loads(r.ok.payload.to_bytes())
        return False, json.loads(r.err.payload.to_bytes())

    failures = []
    replies = []

    def command(label, payload_obj_or_bytes, expect_ok, expect_code=None):
        if isinstance(payload_obj_or_bytes, (bytes, bytearray)):
            payload = bytes(payload_obj_or_bytes)
        else:
            request_v.validate(payload_obj_or_bytes)
            payload = json.dumps(payload_obj_or_bytes).encode()
        ok, body = query(f"legi/{args.robot}/command/python-client", payload)
        replies.append({"label": label, "ok": ok, "reply": body})
        if body is None:
            failures.append(f"{label}: no reply")
            return
        try:
            reply_v.validate(body)
        except jsonschema.ValidationError as e:
            failures.append(f"{label}: reply does not validate: {e.message}")
        if ok != expect_ok:
            failures.append(f"{label}: expected ok={expect_ok}, got {body}")
        if expect_code is not None and body.get("result", {}).get("error", {}).get("code") != expect_code:
            failures.append(f"{label}: expected code {expect_code}, got {body}")
        return body

    request_ids = itertools.count(1)

    def req(command_obj):
        # A fresh request id each time: the robot answers a reused one with its first reply.
        return {"schema_version": 2, "robot_id": args.robot, "operator": "python-client",
                "request_id": f"py-{next(request_ids)}", "command": command_obj}

    # Wait until the robot has something to approve, so a plan has been published.
    ok_status = None
    while time.time() < deadline:
        ok, status = query(f"legi/{args.robot}/status")
        if ok:
            ok_status = status
            validators["status"].validate(status)
            if status["state"] == "awaiting_approval":
                break
        time.sleep(0.2)
    ok, plan = query(f"legi/{args.robot}/plan")
    if ok:
        validators["plans"].validate(plan)
    else:
        failures.append(f"plan query: {plan}")

    taken = command("lease_take", req({"type": "lease_take"}), True) or {}
    epoch = ((taken.get("result") or {}).get("lease") or {}).get("epoch", 0)
    command("malformed", b"{this is not json", False, "malformed_request")
    bad_version = json.dumps({**req({"type": "abort"}), "schema_version": 7}).encode()
    command("wrong version", bad_version, False, "unsupported_schema_version")
    unknown = {"type": "approve", "plan_id": f"{args.robot}-p0", "plan_hash": "0" * 64, "lease_epoch": epoch}
    command("unknown plan", req(unknown), False, "unknown_plan")
    if ok:
        # Approve the exact plan shown, so the push runs and effort telemetry flows.
        approve = {"type": "approve", "plan_id": plan["plan_id"], "plan_hash": plan["plan_hash"], "lease_epoch": epoch}
        command("approve", req(approve), True)

    # Events of the commands above, and at least one of everything else, must arrive. The
    # lease lapses without heartbeats (5 s by default): keep it like any operator would.
    last_beat = time.time()
    while time.time() < deadline:
        with lock:
            if all(seen[t] > 0 for t in TOPIC_SCHEMA):
                break
        if time.time() - last_beat > 1.0:
            last_beat = time.time()
            ok_beat, body = query(f"legi/{args.robot}/command/python-client", json.dumps(req({"type": "heartbeat"})).encode())
            if not ok_beat:
                failures.append(f"heartbeat refused: {body}")
        time.sleep(0.2)
    command("abort", req({"type": "abort"}), True)
    command("lease_release", req({"type": "lease_release"}), True)
    time.sleep(0.5)
    sub.undeclare()
    session.close()

    with lock:
        for t in TOPIC_SCHEMA:
            if seen[t] == 0:
                failures.append(f"no {t} message received")
        summary = {"alive": alive, "seen": seen, "invalid": invalid, "replies": replies, "failures": failures,
                   "status": ok_status}
    print(json.dumps(summary))
    return 0 if not failures and not invalid else 1


if __name__ == "__main__":
    sys.exit(main())
