//! Teaching labs on the server and the command line: the class sheet equals the single
//! computations, answers only with the instructor token (and never in the logs), the
//! grader's verdicts on progress files built from a sheet, and bad input.

mod common;

use common::*;
use coopsim_api::{AnswerValue, LabProgress};
use coopsim_server::labs::{InstructorToken, LabClassSheet, read_sheet};
use coopsim_server::{ServeConfig, Server};
use coopsim_sim::labs;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const TOKEN: &str = "teacher-token-0123456789abcdef";
const WRONG: &str = "student-guess-0123456789abcdef";
/// The cheapest lab to compute (two steps of a few seconds) with a choice question.
const LAB: &str = "quaternion-equilibria";

fn with_token(db: &Path, workers: usize) -> ServeConfig {
    let mut c = config(db, limits(workers));
    c.instructor_token = Some(InstructorToken::new(TOKEN).unwrap());
    c
}

async fn start_config(c: ServeConfig) -> TestServer {
    serve(Server::start(c).await.expect("server starts"))
}

/// A GET with an optional bearer token: status, `WWW-Authenticate`, body.
async fn get_as(s: &TestServer, path: &str, token: Option<&str>) -> (u16, Option<String>, String) {
    let mut rq = s.http.get(s.url(path));
    if let Some(t) = token {
        rq = rq.bearer_auth(t);
    }
    let r = rq.send().await.unwrap();
    let status = r.status().as_u16();
    let www = r
        .headers()
        .get("www-authenticate")
        .map(|v| v.to_str().unwrap().to_string());
    (status, www, r.text().await.unwrap())
}

async fn post_class(s: &TestServer, lab: &str, body: &Value, token: Option<&str>) -> (u16, Value) {
    let mut rq = s
        .http
        .post(s.url(&format!("/v1/labs/{lab}/class")))
        .json(body);
    if let Some(t) = token {
        rq = rq.bearer_auth(t);
    }
    let r = rq.send().await.unwrap();
    let status = r.status().as_u16();
    let text = r.text().await.unwrap();
    (
        status,
        serde_json::from_str(&text).unwrap_or(Value::String(text)),
    )
}

/// Waits for a job to end (a class of 30 takes a while on a loaded machine).
async fn wait_end(s: &TestServer, id: u64) -> Value {
    let t0 = Instant::now();
    loop {
        let (_, job) = s.get(&format!("/v1/jobs/{id}")).await;
        if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap_or("")) {
            return job;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "class {id} never ended: {job}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn lab() -> coopsim_api::Lab {
    labs::lab(LAB).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_class_sheet_of_30_students_equals_30_single_computations() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start_config(with_token(&dir.path().join("db"), 2)).await;
    let students: Vec<String> = (1..=30).map(|i| format!("student-{i:02}")).collect();
    let (status, job) = post_class(
        &s,
        LAB,
        &json!({"students": students, "label": "class of 30"}),
        Some(TOKEN),
    )
    .await;
    assert_eq!(status, 202, "{job}");
    assert_eq!(job["kind"], "class");
    assert_eq!(job["progress"]["runs_total"], 30);
    let id = job["id"].as_u64().unwrap();
    // The 30 single computations, natively, while the server works.
    let l = lab();
    let ids = students.clone();
    let single = tokio::task::spawn_blocking(move || {
        ids.iter()
            .map(|st| labs::answers_of(&l, labs::seed_of(st)).unwrap())
            .collect::<Vec<_>>()
    });
    let end = wait_end(&s, id).await;
    assert_eq!(end["status"], "succeeded", "{end}");
    assert_eq!(end["progress"]["runs_done"], 30);
    let single = single.await.unwrap();

    let (status, _, text) = get_as(&s, &format!("/v1/jobs/{id}/result"), Some(TOKEN)).await;
    assert_eq!(status, 200, "{text}");
    let sheet: LabClassSheet = serde_json::from_str(&text).unwrap();
    assert_eq!(sheet.format, "coopsim-lab-class-v1");
    assert_eq!((sheet.students, sheet.succeeded, sheet.failed), (30, 30, 0));
    assert_eq!(sheet.columns, labs::sheet_columns(&lab()));
    for ((row, st), (v, a)) in sheet.rows.iter().zip(&students).zip(&single) {
        assert_eq!(&row.student, st);
        assert_eq!(row.seed, labs::seed_of(st));
        assert_eq!(row.values, v.values, "{st}: variant values");
        assert_eq!(row.answers, a.answers, "{st}: the answers, bit for bit");
    }
    // The CSV sheet reads back (as the grader reads it) to the same answers.
    let (status, _, csv) = get_as(&s, &format!("/v1/jobs/{id}/series.csv"), Some(TOKEN)).await;
    assert_eq!(status, 200);
    let back = read_sheet(&lab(), "sheet.csv", &csv).unwrap();
    assert_eq!(back.len(), 30);
    for (st, (_, a)) in students.iter().zip(&single) {
        assert_eq!(back[st].answers, a.answers, "{st}: CSV round trip");
        assert_eq!(back[st].seed, a.seed);
    }
    let mut rd = csv::Reader::from_reader(csv.as_bytes());
    let header: Vec<String> = rd.headers().unwrap().iter().map(String::from).collect();
    let first: Vec<String> = rd
        .records()
        .next()
        .unwrap()
        .unwrap()
        .iter()
        .map(String::from)
        .collect();
    assert_eq!(
        labs::answers_from_row(&lab(), &header, &first),
        single[0].1.answers
    );
    // The summary plot: one panel per question.
    let (status, _, svg) =
        get_as(&s, &format!("/v1/jobs/{id}/plots/answers.svg"), Some(TOKEN)).await;
    assert_eq!(status, 200);
    assert!(
        svg.starts_with("<svg") && svg.contains("30 students"),
        "{svg:.300}"
    );
    for q in &lab().questions {
        assert!(svg.contains(&format!("\n{}", q.id)), "panel {}", q.id);
    }
    let (status, _, _) = get_as(
        &s,
        &format!("/v1/jobs/{id}/plots/lyapunov.svg"),
        Some(TOKEN),
    )
    .await;
    assert_eq!(status, 404, "a class has answers.svg only");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn answers_only_with_the_instructor_token() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start_config(with_token(&dir.path().join("db"), 1)).await;
    let seed = labs::seed_of("ada.lovelace");
    let variant = format!("/v1/labs/{LAB}/variants/{seed}");
    // Anyone gets the variant, without answers.
    let (status, _, body) = get_as(&s, &variant, None).await;
    assert_eq!(status, 200, "{body}");
    let v: Value = serde_json::from_str(&body).unwrap();
    assert!(v.get("answers").is_none(), "no answers without the token");
    let want = labs::variant(&lab(), seed, None).unwrap();
    assert_eq!(v["variant"], serde_json::to_value(&want).unwrap());
    // A wrong token, or a header that is not a bearer token: 401 with WWW-Authenticate.
    for t in [Some(WRONG), Some(&TOKEN[..TOKEN.len() - 1])] {
        let (status, www, body) = get_as(&s, &variant, t).await;
        assert_eq!(status, 401, "{body}");
        assert!(www.unwrap().starts_with("Bearer"));
        assert!(!body.contains("\"answers\""));
        let p: Value = serde_json::from_str(&body).unwrap();
        assert_eq!(p["type"], "/problems/unauthorized");
    }
    let r = s
        .http
        .get(s.url(&variant))
        .header("authorization", format!("Basic {TOKEN}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 401);
    // The instructor gets the answers, equal to the native computation.
    let (status, _, body) = get_as(&s, &variant, Some(TOKEN)).await;
    assert_eq!(status, 200, "{body}");
    let v: Value = serde_json::from_str(&body).unwrap();
    let (_, a) = labs::answers_of(&lab(), seed).unwrap();
    assert_eq!(v["answers"], serde_json::to_value(&a).unwrap());
    // The class: 401 without the token or with another one, before the body is read.
    let body = json!({"students": ["ada", "bob"]});
    assert_eq!(post_class(&s, LAB, &body, None).await.0, 401);
    assert_eq!(post_class(&s, LAB, &body, Some(WRONG)).await.0, 401);
    let r = s
        .http
        .post(s.url(&format!("/v1/labs/{LAB}/class")))
        .header("content-type", "text/plain")
        .body("x")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 401, "401 comes before 415");
    let (status, job) = post_class(&s, LAB, &body, Some(TOKEN)).await;
    assert_eq!(status, 202, "{job}");
    let id = job["id"].as_u64().unwrap();
    // Its status is public (no answers in it); its sheet is not.
    let end = wait_end(&s, id).await;
    assert_eq!(end["status"], "succeeded");
    assert!(!end.to_string().contains("answers"));
    // Its event stream is a job's: the final status, without answers.
    let events = s.text(&format!("/v1/jobs/{id}/events")).await;
    assert!(
        events.contains("event: status") && events.contains("\"kind\":\"class\""),
        "{events}"
    );
    assert!(!events.contains("answers"), "{events}");
    for route in ["result", "series.csv", "plots/answers.svg"] {
        let path = format!("/v1/jobs/{id}/{route}");
        for t in [None, Some(WRONG)] {
            let (status, www, body) = get_as(&s, &path, t).await;
            assert_eq!(status, 401, "{route} with {t:?}: {body}");
            assert!(www.is_some());
        }
        assert_eq!(get_as(&s, &path, Some(TOKEN)).await.0, 200, "{route}");
    }
    // Nobody but the instructor cancels or deletes a class (found in review: a student
    // could delete the class's sheet).
    for t in [None, Some(WRONG)] {
        let mut rq = s.http.delete(s.url(&format!("/v1/jobs/{id}")));
        if let Some(t) = t {
            rq = rq.bearer_auth(t);
        }
        assert_eq!(rq.send().await.unwrap().status().as_u16(), 401, "{t:?}");
        let mut rq = s
            .http
            .post(s.url(&format!("/v1/jobs/{id}/cancel")))
            .json(&serde_json::json!({}));
        if let Some(t) = t {
            rq = rq.bearer_auth(t);
        }
        assert_eq!(rq.send().await.unwrap().status().as_u16(), 401, "{t:?}");
    }
    assert_eq!(
        get_as(&s, &format!("/v1/jobs/{id}/result"), Some(TOKEN))
            .await
            .0,
        200,
        "still there"
    );
    // Runs and sweeps stay open to all.
    let run = s.submit(&short("consistent", 0.2)).await;
    s.wait_terminal(run).await;
    assert_eq!(
        get_as(&s, &format!("/v1/jobs/{run}/result"), None).await.0,
        200
    );
    s.stop().await;

    // A server without a token has no answers at all: 403, which says how to turn them on.
    let dir2 = tempfile::tempdir().unwrap();
    let mut open = start(&dir2.path().join("db"), limits(1)).await;
    let (status, _, body) = get_as(&open, &variant, None).await;
    assert_eq!(status, 200);
    assert!(!body.contains("\"answers\""));
    let (status, _, body) = get_as(&open, &variant, Some(TOKEN)).await;
    assert_eq!(status, 403, "{body}");
    assert!(body.contains("--instructor-token"), "{body}");
    let (status, p) = post_class(&open, LAB, &body_of(&["ada"]), Some(TOKEN)).await;
    assert_eq!(status, 403, "{p}");
    assert_eq!(p["type"], "/problems/instructor-disabled");
    let (status, p) = post_class(&open, LAB, &body_of(&["ada"]), None).await;
    assert_eq!(status, 401, "no credentials: authenticate first");
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("this server has none"),
        "{p}"
    );
    open.stop().await;
}

fn body_of(students: &[&str]) -> Value {
    json!({ "students": students })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lab_routes_and_bad_class_requests() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = with_token(&dir.path().join("db"), 1);
    cfg.limits.max_sweep_runs = 5;
    let mut s = start_config(cfg).await;
    let (status, list) = s.get("/v1/labs").await;
    assert_eq!(status, 200);
    let ids: Vec<&str> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids.len(), 6);
    assert!(ids.contains(&LAB));
    let (status, l) = s.get(&format!("/v1/labs/{LAB}")).await;
    assert_eq!(status, 200);
    assert_eq!(l, serde_json::to_value(lab()).unwrap());
    assert!(!l.to_string().contains("\"answers\""));
    assert_eq!(s.get("/v1/labs/no-such-lab").await.0, 404);
    let (status, p) = s.get(&format!("/v1/labs/{LAB}/variants/-1")).await;
    assert_eq!(
        (status, p["errors"][0]["field"].as_str()),
        (400, Some("{seed}"))
    );
    assert_eq!(
        s.get(&format!("/v1/labs/{LAB}/variants/18446744073709551616"))
            .await
            .0,
        400
    );
    assert_eq!(s.get("/v1/labs/nope/variants/1").await.0, 404);
    let (status, v) = s
        .get(&format!("/v1/labs/{LAB}/variants/18446744073709551615"))
        .await;
    assert_eq!(status, 200, "{v}");
    assert_eq!(v["variant"]["seed"].as_u64(), Some(u64::MAX));
    let r = s.http.get(s.url("/v1/schema/lab")).send().await.unwrap();
    assert_eq!(r.headers()["content-type"], "application/schema+json");
    let schema: Value = r.json().await.unwrap();
    assert_eq!(schema["$id"], "/v1/schema/lab");
    for key in ["Lab", "LabQuestion", "AnswerSpec", "VariantParam"] {
        assert!(schema["$defs"].get(key).is_some() || key == "Lab", "{key}");
    }
    assert!(schema["properties"].get("questions").is_some());

    // Every bad class request names the field.
    let bad = |body: Value, field: &'static str| (body, field);
    let long = "x".repeat(201);
    let cases = [
        bad(json!({"students": []}), "/students"),
        bad(json!({"students": ["ada", " ada "]}), "/students/1"),
        bad(json!({"students": ["ada", "   "]}), "/students/1"),
        bad(json!({"students": ["a\u{7}b"]}), "/students/0"),
        bad(json!({"students": [long]}), "/students/0"),
        bad(
            json!({"students": ["a", "b", "c", "d", "e", "f"]}),
            "/students",
        ),
        bad(
            json!({"students": ["ada"], "label": "y".repeat(201)}),
            "/label",
        ),
        bad(json!({"students": ["ada"], "extra": 1}), ""),
        bad(json!({"students": "ada"}), "/students"),
        bad(json!({"students": [1]}), "/students/0"),
    ];
    for (body, field) in cases {
        let (status, p) = post_class(&s, LAB, &body, Some(TOKEN)).await;
        assert_eq!(status, 422, "{body}: {p}");
        let named = p["errors"][0]["field"].as_str().unwrap();
        assert!(
            named == field || (field.is_empty() && p["detail"].as_str().unwrap().contains("extra")),
            "{body}: {p}"
        );
    }
    let (status, p) = post_class(&s, "nope", &body_of(&["ada"]), Some(TOKEN)).await;
    assert_eq!(status, 404, "{p}");
    let r = s
        .http
        .post(s.url(&format!("/v1/labs/{LAB}/class")))
        .bearer_auth(TOKEN)
        .header("content-type", "application/json")
        .body("{\"students\": [")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    let r = s
        .http
        .post(s.url(&format!("/v1/labs/{LAB}/class")))
        .bearer_auth(TOKEN)
        .body("{}")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 415);
    // Cross-origin pages may not start a class, token or not.
    let r = s
        .http
        .post(s.url(&format!("/v1/labs/{LAB}/class")))
        .bearer_auth(TOKEN)
        .header("origin", "http://evil.example")
        .json(&body_of(&["ada"]))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 403);
    // A class is a job like the others: listed, cancelled (by the instructor), deleted.
    let (status, job) =
        post_class(&s, LAB, &body_of(&["a", "b", "c", "d", "e"]), Some(TOKEN)).await;
    assert_eq!(status, 202);
    let id = job["id"].as_u64().unwrap();
    let (_, list) = s.get("/v1/jobs?limit=5").await;
    assert!(
        list["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .any(|j| j["id"] == id && j["kind"] == "class")
    );
    let (status, _) = s.post(&format!("/v1/jobs/{id}/cancel"), &json!({})).await;
    assert_eq!(status, 401, "the instructor's token is needed");
    let r = s
        .http
        .post(s.url(&format!("/v1/jobs/{id}/cancel")))
        .bearer_auth(TOKEN)
        .json(&json!({}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let end = wait_end(&s, id).await;
    assert_eq!(end["status"], "cancelled");
    let (status, _, _) = get_as(&s, &format!("/v1/jobs/{id}/result"), Some(TOKEN)).await;
    assert_eq!(status, 409);
    let r = s
        .http
        .delete(s.url(&format!("/v1/jobs/{id}")))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 204);
    s.stop().await;
}

/// The log of a server at the most verbose level holds neither the token nor a wrong
/// one presented to it; `serve --help` does not print the token from the environment.
#[test]
fn the_token_is_never_logged() {
    use std::io::{BufRead, BufReader};
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_coopsim"))
        .args(["serve", "--addr", "127.0.0.1:0", "--workers", "1", "--db"])
        .arg(dir.path().join("db"))
        .env("COOPSIM_INSTRUCTOR_TOKEN", TOKEN)
        .env("COOPSIM_LOG", "trace")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut log = Vec::new();
    let url = loop {
        let line = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("the server starts");
        let found = line
            .strip_prefix("coopsim serving on ")
            .and_then(|r| r.split_whitespace().next())
            .map(String::from);
        log.push(line);
        if let Some(u) = found {
            break u;
        }
    };
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let http = reqwest::Client::new();
        let seed = labs::seed_of("ada");
        // The right token is let in (200; an empty class is a 422 of the body), the
        // wrong one is not (401 on both routes).
        for (t, variant, class) in [(TOKEN, 200, 422), (WRONG, 401, 401)] {
            let r = http
                .get(format!("{url}/v1/labs/{LAB}/variants/{seed}"))
                .bearer_auth(t)
                .send()
                .await
                .unwrap();
            assert_eq!(r.status().as_u16(), variant, "variant with {t:?}");
            let r = http
                .post(format!("{url}/v1/labs/{LAB}/class"))
                .bearer_auth(t)
                .json(&json!({"students": []}))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status().as_u16(), class, "class with {t:?}");
        }
    });
    std::thread::sleep(Duration::from_millis(300));
    let _ = child.kill();
    let _ = child.wait();
    let _ = reader.join();
    log.extend(rx.try_iter());
    // Without the colour codes of the terminal format.
    let mut plain = String::new();
    let mut chars = log.join("\n").chars().collect::<Vec<_>>().into_iter();
    while let Some(ch) = chars.next() {
        if ch == '\u{1b}' {
            for c in chars.by_ref() {
                if c == 'm' {
                    break;
                }
            }
        } else {
            plain.push(ch);
        }
    }
    let log = plain;
    assert!(
        log.contains("instructor_token=true"),
        "the start says a token is set"
    );
    assert!(
        log.contains("/v1/labs/"),
        "requests are traced at this level:\n{log:.2000}"
    );
    assert!(!log.contains(TOKEN), "the token is in the log");
    assert!(!log.contains(WRONG), "a presented token is in the log");
    assert!(
        !log.to_ascii_lowercase().contains("bearer"),
        "an Authorization header is in the log"
    );
    let help = Command::new(env!("CARGO_BIN_EXE_coopsim"))
        .args(["serve", "--help"])
        .env("COOPSIM_INSTRUCTOR_TOKEN", TOKEN)
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains("COOPSIM_INSTRUCTOR_TOKEN") && !help.contains(TOKEN),
        "{help}"
    );
    // A token too short to be one is refused at the start, without echoing it.
    let out = Command::new(env!("CARGO_BIN_EXE_coopsim"))
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--instructor-token",
            "letmein",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--instructor-token") && !err.contains("letmein"),
        "{err}"
    );
}

// ---------------------------------------------------------------------------------------
// coopsim lab grade

fn coopsim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_coopsim"))
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn progress(student: &str, answers: &[(&str, String)]) -> String {
    let p = LabProgress {
        format: "coopsim-lab-progress-v1".into(),
        lab: LAB.into(),
        student: student.into(),
        seed: labs::seed_of(student),
        answers: answers
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect(),
        tries: BTreeMap::new(),
        steps_done: vec![1, 2],
        saved_at: Some("2026-12-18T17:00:00Z".into()),
    };
    serde_json::to_string_pretty(&p).unwrap()
}

/// A wrong answer to `a`: twice it plus one, or the other choice.
fn wrong(a: &AnswerValue) -> String {
    match a {
        AnswerValue::Number(x) => format!("{}", 2.0 * x + 1.0),
        AnswerValue::Choice(c) => if c == "A" { "B" } else { "A" }.into(),
    }
}

fn right(a: &AnswerValue) -> String {
    match a {
        AnswerValue::Number(x) => format!("{x}"),
        AnswerValue::Choice(c) => c.to_lowercase(), // the page accepts either case
    }
}

#[test]
fn cli_grades_progress_files_against_the_sheet() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The sheet, computed locally (the same CSV as the server's class job).
    let list = write(d, "class.txt", "# lab 6\nada\n\n  bob  \ncy\n");
    let out = coopsim()
        .args(["lab", "sheet", LAB])
        .arg(&list)
        .arg("--out")
        .arg(d.join("sheet.csv"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(d.join("sheet.csv")).unwrap();
    let sheet = read_sheet(&lab(), "sheet.csv", &csv).unwrap();
    assert_eq!(sheet.keys().collect::<Vec<_>>(), ["ada", "bob", "cy"]);
    for (st, e) in &sheet {
        assert_eq!(
            e.answers,
            labs::answers_of(&lab(), labs::seed_of(st))
                .unwrap()
                .1
                .answers
        );
    }
    let qs: Vec<String> = lab().questions.iter().map(|q| q.id.clone()).collect();
    let a = |st: &str, q: &str| sheet[st].answers[q].clone();
    // ada: all right; bob: the first wrong, the second unreadable, the last unanswered;
    // cy: the seed as decimal text (as the page writes it), the last one wrong.
    let ada: Vec<(&str, String)> = qs
        .iter()
        .map(|q| (q.as_str(), right(&a("ada", q))))
        .collect();
    let n = qs.len();
    let mut bob: Vec<(&str, String)> = vec![
        (qs[0].as_str(), wrong(&a("bob", &qs[0]))),
        (qs[1].as_str(), "about ten".into()),
    ];
    bob.extend(
        qs[2..n - 1]
            .iter()
            .map(|q| (q.as_str(), right(&a("bob", q)))),
    );
    let mut cy: Vec<(&str, String)> = qs[..n - 1]
        .iter()
        .map(|q| (q.as_str(), right(&a("cy", q))))
        .collect();
    cy.push((qs[n - 1].as_str(), wrong(&a("cy", &qs[n - 1]))));
    let mut cy_doc: Value = serde_json::from_str(&progress("cy", &cy)).unwrap();
    cy_doc["seed"] = json!(labs::seed_of("cy").to_string());
    let files = [
        write(d, "ada.json", &progress("ada", &ada)),
        write(d, "bob.json", &progress("bob", &bob)),
        write(d, "cy.json", &cy_doc.to_string()),
    ];
    let out = coopsim()
        .args(["lab", "grade", LAB])
        .arg(d.join("sheet.csv"))
        .args(&files)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let grades: Vec<coopsim_api::LabGrade> = serde_json::from_slice(&out.stdout).unwrap();
    let verdicts =
        |i: usize| -> Vec<String> { qs.iter().map(|q| grades[i].verdicts[q].clone()).collect() };
    assert_eq!(verdicts(0), vec!["right"; n]);
    assert_eq!(grades[0].right as usize, n);
    let mut want_bob = vec!["wrong".to_string(), "unreadable".into()];
    want_bob.extend(vec!["right".to_string(); n - 3]);
    want_bob.push("unanswered".into());
    assert_eq!(verdicts(1), want_bob);
    assert_eq!(grades[1].right as usize, n - 3);
    let mut want_cy = vec!["right".to_string(); n - 1];
    want_cy.push("wrong".into());
    assert_eq!(verdicts(2), want_cy);
    // The table: one line per student with the score.
    let out = coopsim()
        .args(["lab", "grade", LAB])
        .arg(d.join("sheet.csv"))
        .args(&files)
        .output()
        .unwrap();
    assert!(out.status.success());
    let table = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 4, "{table}");
    assert!(lines[0].starts_with("student") && lines[0].ends_with("score"));
    assert!(
        lines[1].starts_with("ada") && lines[1].ends_with(&format!("{n}/{n}")),
        "{table}"
    );
    assert!(
        lines[2].starts_with("bob")
            && lines[2].contains("unread")
            && lines[2].ends_with(&format!("{}/{n}", n - 3)),
        "{table}"
    );
    // Another student's file for the same id (a different seed) is graded with a warning.
    let mut other: Value = serde_json::from_str(&progress("ada", &ada)).unwrap();
    other["seed"] = json!(7);
    let f = write(d, "ada-other.json", &other.to_string());
    let out = coopsim()
        .args(["lab", "grade", LAB])
        .arg(d.join("sheet.csv"))
        .arg(&f)
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("worked on seed 7"));
    // lab list / show / variant / answers.
    let out = coopsim()
        .args(["lab", "variant", LAB, "--student", "ada"])
        .output()
        .unwrap();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["seed"].as_u64(), Some(labs::seed_of("ada")));
    let out = coopsim()
        .args(["lab", "answers", LAB, "--seed", "0"])
        .output()
        .unwrap();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v,
        serde_json::to_value(labs::answers_of(&lab(), 0).unwrap().1).unwrap()
    );
    assert!(
        coopsim()
            .args(["lab", "list"])
            .output()
            .unwrap()
            .stdout
            .len()
            > 100
    );
    let out = coopsim().args(["lab", "show", LAB]).output().unwrap();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["id"], LAB);
}

/// Runs `coopsim lab grade` and returns (exit code, stdout, stderr).
fn grade(args: &[&Path]) -> (Option<i32>, String, String) {
    let out = coopsim()
        .args(["lab", "grade", LAB])
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn cli_grade_names_the_file_line_and_field_of_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let l = lab();
    // A sheet written by hand from the native computation (as the server writes it).
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(labs::sheet_columns(&l)).unwrap();
    for st in ["ada", "bob"] {
        let (v, a) = labs::answers_of(&l, labs::seed_of(st)).unwrap();
        w.write_record(labs::sheet_row(st, &v, &a)).unwrap();
    }
    let good = String::from_utf8(w.into_inner().unwrap()).unwrap();
    let sheet = write(d, "sheet.csv", &good);
    let ada = write(d, "ada.json", &progress("ada", &[("q1", "1".into())]));

    let expect = |args: &[&Path], needles: &[&str]| {
        let (code, _, err) = grade(args);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        for n in needles {
            assert!(err.contains(n), "{args:?}: {n:?} not in {err:?}");
        }
        assert!(!err.contains("panicked"), "{err}");
    };
    // The sheet: a missing question column, a cell that is not a number, an edited
    // seed, a choice that is not A/B, a ragged row, a repeated student, another lab.
    let lines: Vec<&str> = good.lines().collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let q1 = header.iter().position(|h| *h == "q1").unwrap();
    let q4 = header.iter().position(|h| *h == "q4").unwrap();
    let edit = |line: usize, col: usize, value: &str| {
        let mut rows: Vec<Vec<String>> = lines
            .iter()
            .map(|l| l.split(',').map(String::from).collect())
            .collect();
        rows[line][col] = value.into();
        rows.iter()
            .map(|r| r.join(","))
            .collect::<Vec<_>>()
            .join("\n")
            + "\n"
    };
    let no_q3 = lines
        .iter()
        .map(|l| {
            let mut c: Vec<&str> = l.split(',').collect();
            c.remove(header.iter().position(|h| *h == "q3").unwrap());
            c.join(",")
        })
        .collect::<Vec<_>>()
        .join("\n");
    expect(
        &[&write(d, "a.csv", &no_q3), &ada],
        &["a.csv", "line 1", "\"q3\""],
    );
    expect(
        &[&write(d, "b.csv", &edit(2, q1, "1.2.3")), &ada],
        &["b.csv", "line 3", "\"q1\"", "not a number"],
    );
    expect(
        &[&write(d, "c.csv", &edit(1, 1, "12345")), &ada],
        &["c.csv", "line 2", "\"seed\""],
    );
    expect(
        &[&write(d, "e.csv", &edit(1, q4, "C")), &ada],
        &["e.csv", "line 2", "\"q4\"", "A or B"],
    );
    expect(
        &[&write(d, "f.csv", &format!("{good}ada,1\n")), &ada],
        &["f.csv", "line 4"],
    );
    let dup = format!("{good}{}\n", lines[1]);
    expect(
        &[&write(d, "g.csv", &dup), &ada],
        &["g.csv", "line 4", "also on line 2"],
    );
    let other = labs::lab("task-space").unwrap();
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(labs::sheet_columns(&other)).unwrap();
    let other_csv = String::from_utf8(w.into_inner().unwrap()).unwrap();
    expect(
        &[&write(d, "h.csv", &other_csv), &ada],
        &["h.csv", "line 1", "no column"],
    );
    expect(
        &[&d.join("missing.csv"), &ada],
        &["cannot read", "missing.csv"],
    );

    // Progress files: each bad one is named with its field, the good ones still graded.
    let doc: Value = serde_json::from_str(&progress("bob", &[("q1", "1".into())])).unwrap();
    let with = |k: &str, v: Value| {
        let mut d = doc.clone();
        d[k] = v;
        d.to_string()
    };
    let cases = [
        (
            "p1.json",
            "{\"format\": ".to_string(),
            vec!["p1.json", "line 1 column", "not JSON"],
        ),
        (
            "p2.json",
            with("format", json!("coopsim-lab-progress-v0")),
            vec!["p2.json", "/format"],
        ),
        (
            "p3.json",
            with("answers", json!({"q1": 1.5})),
            vec!["p3.json", "/answers/q1"],
        ),
        (
            "p4.json",
            with("student", json!("zoe")),
            vec!["p4.json", "/student", "not on the sheet"],
        ),
        (
            "p5.json",
            with("lab", json!("task-space")),
            vec!["p5.json", "/lab"],
        ),
        (
            "p6.json",
            with("seed", json!("twelve")),
            vec!["p6.json", "/seed"],
        ),
        ("p7.json", with("extra", json!(1)), vec!["p7.json", "extra"]),
    ];
    for (name, text, needles) in cases {
        let f = write(d, name, &text);
        let (code, out, err) = grade(&[&sheet, &ada, &f]);
        assert_eq!(code, Some(2), "{name}: {err}");
        for n in needles {
            assert!(err.contains(n), "{name}: {n:?} not in {err:?}");
        }
        assert!(
            out.lines().any(|l| l.starts_with("ada")),
            "{name}: the good file is graded:\n{out}"
        );
    }
    expect(
        &[&sheet, &d.join("nobody.json")],
        &["cannot read", "nobody.json"],
    );
    let (code, _, err) = {
        let out = coopsim()
            .args(["lab", "grade", "no-such-lab"])
            .arg(&sheet)
            .arg(&ada)
            .output()
            .unwrap();
        (
            out.status.code(),
            (),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    assert_eq!(code, Some(2));
    assert!(err.contains("no lab \"no-such-lab\""), "{err}");
}

/// A class stopped midway (the server shuts down) resumes at the next start with the
/// students that have no row yet, and its sheet is still the single computations'.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_class_stopped_midway_resumes_with_the_missing_students() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    let mut s = start_config(with_token(&db, 1)).await;
    const N: u64 = 8;
    let students: Vec<String> = (0..N).map(|i| format!("late-{i}")).collect();
    let (status, job) = post_class(&s, LAB, &json!({"students": students}), Some(TOKEN)).await;
    assert_eq!(status, 202, "{job}");
    let id = job["id"].as_u64().unwrap();
    s.wait_for(id, |j| {
        let done = j["progress"]["runs_done"].as_u64().unwrap_or(0);
        j["status"] == "running" && (2..N - 1).contains(&done)
    })
    .await;
    s.stop().await;
    let stored: i64 = rusqlite::Connection::open(&db)
        .unwrap()
        .query_row(
            "SELECT COUNT(*) FROM sweep_rows WHERE job = ?1",
            [id as i64],
            |r| r.get(0),
        )
        .unwrap();
    assert!((2..N as i64).contains(&stored), "{stored} students stored");
    let mut s = start_config(with_token(&db, 1)).await;
    let end = wait_end(&s, id).await;
    assert_eq!(end["status"], "succeeded", "{end}");
    assert_eq!(end["attempts"], 2);
    let metrics = s.text("/metrics").await;
    let runs: f64 = metrics
        .lines()
        .find_map(|l| l.strip_prefix("coopsim_runs_total "))
        .unwrap()
        .parse()
        .unwrap();
    let per_student = labs::steps_needed(&lab()).len() as i64;
    assert_eq!(
        runs as i64,
        (N as i64 - stored) * per_student,
        "only the missing students ran"
    );
    let (_, _, text) = get_as(&s, &format!("/v1/jobs/{id}/result"), Some(TOKEN)).await;
    let sheet: LabClassSheet = serde_json::from_str(&text).unwrap();
    assert_eq!(sheet.rows.len() as u64, N);
    for (row, st) in sheet.rows.iter().zip(&students) {
        let (_, a) = labs::answers_of(&lab(), labs::seed_of(st)).unwrap();
        assert_eq!((&row.student, &row.answers), (st, &a.answers));
    }
    s.stop().await;
}
