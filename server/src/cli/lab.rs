//! `coopsim lab ...`: the teaching labs, a student's variant and answers, a class
//! sheet computed here, grading of handed-in progress files.

use super::{Failure, invalid};
use clap::Subcommand;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum LabCommand {
    /// List the shipped labs.
    List,
    /// Print a lab (format coopsim-lab-v1) as JSON.
    Show {
        /// A shipped lab's id (see `coopsim lab list`) or a lab file.
        lab: String,
    },
    /// Print a student's variant (the varied parameters and every step's scenario) as JSON.
    Variant {
        /// A shipped lab's id or a lab file.
        lab: String,
        #[command(flatten)]
        who: Who,
    },
    /// Compute a variant's answers (runs the steps the questions need) and print them as JSON.
    Answers {
        /// A shipped lab's id or a lab file.
        lab: String,
        #[command(flatten)]
        who: Who,
    },
    /// Compute a class's instructor sheet here (the CSV of the server's class job).
    Sheet {
        /// A shipped lab's id or a lab file.
        lab: String,
        /// A text file of student ids, one per line (blank lines and `#` comments skipped).
        students: PathBuf,
        /// Write the CSV here instead of stdout.
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
    /// Grade students' progress files against an instructor sheet: a verdict per
    /// question and a score per student.
    Grade {
        /// A shipped lab's id or a lab file.
        lab: String,
        /// The instructor sheet (CSV, from the server's class job or `coopsim lab sheet`).
        sheet: PathBuf,
        /// The students' exported progress files (coopsim-lab-progress-v1).
        #[arg(required = true)]
        progress: Vec<PathBuf>,
        /// Print the grades as JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

/// Whose variant: a student id or a seed.
#[derive(clap::Args)]
#[group(required = true, multiple = false)]
pub struct Who {
    /// The student id (its seed is the FNV-1a hash of the trimmed id, as in the page).
    #[arg(long)]
    student: Option<String>,
    /// The seed (0: the reference variant).
    #[arg(long)]
    seed: Option<u64>,
}

fn json_out(value: &impl serde::Serialize) -> Result<(), Failure> {
    let json = serde_json::to_string_pretty(value).map_err(|e| Failure {
        message: format!("cannot serialise: {e}"),
        code: 1,
    })?;
    // Written with writeln!, not println!: a closed pipe (`coopsim lab … | head`) ends
    // the output quietly instead of panicking.
    use std::io::Write;
    match writeln!(std::io::stdout().lock(), "{json}") {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(Failure {
            message: format!("cannot write the output: {e}"),
            code: 1,
        }),
        _ => Ok(()),
    }
}

/// `coopsim lab ...`.
pub fn lab(command: LabCommand) -> Result<(), Failure> {
    use coopsim_server::labs as class_labs;
    use coopsim_sim::labs;
    let load = |arg: &str| class_labs::lab_from_arg(arg).map_err(invalid);
    let seed_of = |who: &Who| match (&who.student, who.seed) {
        (Some(s), _) => (labs::seed_of(s), Some(labs::student_id(s).to_string())),
        (None, Some(seed)) => (seed, None),
        (None, None) => (0, None),
    };
    match command {
        LabCommand::List => {
            for l in labs::labs() {
                println!(
                    "{:<26} {} ({}-{} min; equations {})",
                    l.id,
                    l.title,
                    l.minutes[0],
                    l.minutes[1],
                    l.equations.join(", ")
                );
            }
            Ok(())
        }
        LabCommand::Show { lab } => json_out(&load(&lab)?),
        LabCommand::Variant { lab, who } => {
            let l = load(&lab)?;
            let (seed, student) = seed_of(&who);
            let v = labs::variant(&l, seed, student.as_deref())
                .map_err(|e| invalid(format!("lab {}: {e}", l.id)))?;
            json_out(&v)
        }
        LabCommand::Answers { lab, who } => {
            let l = load(&lab)?;
            let (seed, _) = seed_of(&who);
            let (_, a) = labs::answers_of(&l, seed).map_err(|e| Failure {
                message: format!("lab {}, seed {seed}: {e}", l.id),
                code: 1,
            })?;
            json_out(&a)
        }
        LabCommand::Sheet { lab, students, out } => {
            let l = load(&lab)?;
            let name = students.display().to_string();
            let text = std::fs::read_to_string(&students)
                .map_err(|e| invalid(format!("cannot read {name}: {e}")))?;
            let lines: Vec<(usize, String)> = text
                .lines()
                .enumerate()
                .map(|(i, s)| (i + 1, labs::student_id(s).to_string()))
                .filter(|(_, s)| !s.is_empty() && !s.starts_with('#'))
                .collect();
            let ids: Vec<String> = lines.iter().map(|(_, s)| s.clone()).collect();
            let ids = class_labs::check_students(&ids).map_err(|(i, p)| {
                let line = i.and_then(|i| lines.get(i)).map_or(0, |(n, _)| *n);
                invalid(format!("{name}: line {line}: {p}"))
            })?;
            let t0 = std::time::Instant::now();
            let mut rows = Vec::with_capacity(ids.len());
            for (i, s) in ids.iter().enumerate() {
                eprintln!("{}/{}: {s}", i + 1, ids.len());
                let (status, error, values, answers) =
                    match class_labs::student_answers(&l, s, &mut |_| true) {
                        Ok((v, a)) => {
                            (coopsim_api::JobStatus::Succeeded, None, v.values, a.answers)
                        }
                        Err(e) => {
                            eprintln!("warning: {s}: {e}");
                            let values = labs::variant(&l, labs::seed_of(s), None)
                                .map(|v| v.values)
                                .unwrap_or_default();
                            (
                                coopsim_api::JobStatus::Failed,
                                Some(e.0),
                                values,
                                Default::default(),
                            )
                        }
                    };
                rows.push(class_labs::LabClassRow {
                    index: i as u32,
                    student: s.clone(),
                    seed: labs::seed_of(s),
                    values,
                    status,
                    error,
                    answers,
                });
            }
            let sheet = class_labs::class_sheet(&l, rows, t0.elapsed().as_secs_f64());
            let csv = class_labs::sheet_csv(&sheet).map_err(|e| Failure {
                message: format!("cannot write the sheet: {e}"),
                code: 1,
            })?;
            match out {
                Some(path) => std::fs::write(&path, csv)
                    .map_err(|e| invalid(format!("cannot write {}: {e}", path.display()))),
                None => {
                    print!("{csv}");
                    Ok(())
                }
            }
        }
        LabCommand::Grade {
            lab,
            sheet,
            progress,
            json,
        } => {
            let l = load(&lab)?;
            let sheet_name = sheet.display().to_string();
            let text = std::fs::read_to_string(&sheet)
                .map_err(|e| invalid(format!("cannot read {sheet_name}: {e}")))?;
            let entries = class_labs::read_sheet(&l, &sheet_name, &text).map_err(invalid)?;
            let mut graded = Vec::new();
            let mut bad = 0;
            for p in &progress {
                let name = p.display().to_string();
                let one = std::fs::read_to_string(p)
                    .map_err(|e| format!("cannot read {name}: {e}"))
                    .and_then(|text| class_labs::read_progress(&name, &text))
                    .and_then(|pr| class_labs::grade_progress(&l, &entries, &name, &pr));
                match one {
                    Ok(g) => {
                        for w in &g.warnings {
                            eprintln!("warning: {w}");
                        }
                        graded.push(g);
                    }
                    Err(e) => {
                        eprintln!("error: {e}");
                        bad += 1;
                    }
                }
            }
            if json {
                let grades: Vec<&coopsim_api::LabGrade> = graded.iter().map(|g| &g.grade).collect();
                json_out(&grades)?;
            } else {
                print!("{}", class_labs::grade_table(&l, &graded));
            }
            if bad > 0 {
                return Err(invalid(format!(
                    "{bad} of the {} progress files could not be graded (see above)",
                    progress.len()
                )));
            }
            Ok(())
        }
    }
}
