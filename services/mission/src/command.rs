//! The ground station's console commands, parsed (the same words typed and scripted).

use rop_contracts::msg::Obstacle;

use crate::world::check_obstacle;

/// A parsed ground-station command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    /// Plan segment N.
    Replan(u32),
    /// Hand the latest plans to the interpolator.
    TrajUpload,
    /// Fly the uploaded plans.
    TrajGo,
    /// Pop up an obstacle.
    Popup(Obstacle),
    /// Remove an obstacle.
    Remove(u32),
    /// Move an obstacle.
    Move(u32, f64, f64),
    /// End the run.
    Shutdown,
}

/// Parses one console command (the same words interactively and in a script).
pub fn parse_command(line: &str) -> Result<Command, String> {
    let w: Vec<&str> = line.split_whitespace().collect();
    let num = |i: usize, what: &str| -> Result<f64, String> {
        let s = w
            .get(i)
            .ok_or_else(|| format!("{}: missing {what}", w[0]))?;
        let v: f64 = s
            .parse()
            .map_err(|_| format!("{}: {what} {s:?} is not a number", w[0]))?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(format!("{}: {what} must be finite", w[0]))
        }
    };
    let id = |i: usize| -> Result<u32, String> {
        let s = w.get(i).ok_or_else(|| format!("{}: missing id", w[0]))?;
        s.parse()
            .map_err(|_| format!("{}: id {s:?} is not a whole number", w[0]))
    };
    let arity = |n: usize| -> Result<(), String> {
        if w.len() == n {
            Ok(())
        } else {
            Err(format!(
                "{} takes {} argument(s), got {}",
                w[0],
                n - 1,
                w.len() - 1
            ))
        }
    };
    match w.first().copied() {
        None => Err("empty command".into()),
        Some("replan") => {
            arity(2)?;
            let n = id(1)?;
            if n == 0 {
                return Err("replan: segments are numbered from 1".into());
            }
            Ok(Command::Replan(n))
        }
        Some("trajUpload") => arity(1).map(|_| Command::TrajUpload),
        Some("trajGo") => arity(1).map(|_| Command::TrajGo),
        Some("shutdown") => arity(1).map(|_| Command::Shutdown),
        Some("popup") => {
            arity(6)?;
            let o = Obstacle {
                id: id(1)?,
                north_m: num(2, "north_m")?,
                east_m: num(3, "east_m")?,
                height_m: num(4, "height_m")?,
                b_m2: num(5, "b_m2")?,
                ..Default::default()
            };
            check_obstacle(&o)?;
            Ok(Command::Popup(o))
        }
        Some("remove") => {
            arity(2)?;
            Ok(Command::Remove(id(1)?))
        }
        Some("move") => {
            arity(4)?;
            Ok(Command::Move(id(1)?, num(2, "north_m")?, num(3, "east_m")?))
        }
        Some(other) => Err(format!(
            "unknown command {other:?} (replan N, trajUpload, trajGo, popup ID N E HEIGHT B, remove ID, move ID N E, shutdown)"
        )),
    }
}
