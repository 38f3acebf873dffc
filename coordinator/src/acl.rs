//! Zenoh access control of a TLS run: what each robot's certificate may do at the router.
//!
//! Default deny. Robot `j` (the common name of its certificate, [`crate::pki`]) may put only
//! on its own control key (`.../control/<j>`) and hold only its own liveliness token
//! (`.../alive/agent/<j>`); every robot may subscribe to the tick states, the plans and the
//! coordinator's token, and receives exactly those. So a process holding one robot's
//! certificate (a compromised agent) can neither put a tick state, a plan nor another robot's
//! control: the router drops them before anyone sees them, on top of the per-robot tags of
//! [`messages::auth`] that would reject them anyway. With `--insecure` there are no
//! certificates to name subjects by, and no access control.

use messages::{RunId, Topic, zenoh_alive_key, zenoh_key};
use serde_json::{Value, json};

use crate::pki::robot_common_name;

/// One rule: `permission allow` of `messages` in `flow` on `keys`.
fn rule(id: &str, flow: &str, messages: &[&str], keys: &[String]) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": keys,
    })
}

/// The `access_control` section (JSON) of the router of run `run` with `n` robots.
pub fn access_control(run: &RunId, n: usize) -> Value {
    let tick = zenoh_key(run, Topic::Tick, None);
    let plans = format!("{}/*", zenoh_key(run, Topic::Plans, None));
    let controls = format!("{}/*", zenoh_key(run, Topic::Control, None));
    let coordinator = zenoh_alive_key(run, None);
    let agents_alive = format!("{}/*", zenoh_alive_key(run, Some(0)).trim_end_matches("/0"));
    let mut rules = vec![
        rule(
            "observe",
            "ingress",
            &[
                "declare_subscriber",
                "declare_liveliness_subscriber",
                "liveliness_query",
            ],
            &[tick.clone(), plans.clone(), coordinator.clone()],
        ),
        rule(
            "deliver",
            "egress",
            &[
                "put",
                "liveliness_token",
                "declare_subscriber",
                "declare_liveliness_subscriber",
                "reply",
            ],
            &[tick, plans, coordinator, controls, agents_alive],
        ),
    ];
    let all: Vec<String> = (0..n as u32).map(robot_common_name).collect();
    let mut subjects = vec![json!({ "id": "robots", "cert_common_names": all })];
    let mut policies = vec![json!({ "rules": ["observe", "deliver"], "subjects": ["robots"] })];
    for j in 0..n as u32 {
        let id = robot_common_name(j);
        rules.push(rule(
            &id,
            "ingress",
            &["put", "liveliness_token"],
            &[
                zenoh_key(run, Topic::Control, Some(j)),
                zenoh_alive_key(run, Some(j)),
            ],
        ));
        subjects.push(json!({ "id": id, "cert_common_names": [id] }));
        policies.push(json!({ "rules": [id], "subjects": [id] }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_robot_may_put_only_its_own_control() -> Result<(), messages::MessagesError> {
        let run = RunId::new("acl")?;
        let acl = access_control(&run, 3);
        let rules = acl["rules"].as_array().map_or(0, Vec::len);
        assert_eq!(rules, 2 + 3);
        let r1 = &acl["rules"][3];
        assert_eq!(r1["id"], "robot-1");
        assert_eq!(r1["flows"], json!(["ingress"]));
        let keys: Vec<&str> = r1["key_exprs"]
            .as_array()
            .map(|a| a.iter().filter_map(Value::as_str).collect())
            .unwrap_or_default();
        assert_eq!(
            keys,
            [
                "localgames/v7/acl/control/1",
                "localgames/v7/acl/alive/agent/1"
            ]
        );
        // Nobody may put a tick state or a plan into the router: no ingress put on them.
        for r in acl["rules"].as_array().into_iter().flatten() {
            let ingress = r["flows"] == json!(["ingress"]);
            let puts = r["messages"]
                .as_array()
                .is_some_and(|m| m.contains(&json!("put")));
            let on_tick = r["key_exprs"].to_string().contains("/tick");
            assert!(!(ingress && puts && on_tick), "{r}");
        }
        assert_eq!(acl["default_permission"], "deny");
        Ok(())
    }
}
