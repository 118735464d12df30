//! `oclab plugins`.

use crate::{registry, Failure};
use oclab_core::{Environment, Method, SettingSpec, Settings};

pub fn show(name: Option<&str>) -> Result<(), Failure> {
    let registry = registry();
    match name {
        None => {
            println!("Environments (the `name` of an [[env]] table):\n");
            for env in registry.envs() {
                describe_env(env.as_ref(), false);
            }
            println!("Methods (the `name` of a [[method]] table):\n");
            for method in registry.methods() {
                describe_method(method.as_ref(), false);
            }
            println!("`oclab plugins NAME` shows one plugin in full.");
            Ok(())
        }
        Some(name) => {
            if let Some(env) = registry.env(name) {
                describe_env(env.as_ref(), true);
                Ok(())
            } else if let Some(method) = registry.method(name) {
                describe_method(method.as_ref(), true);
                Ok(())
            } else {
                let all: Vec<&str> = registry
                    .envs()
                    .map(|e| e.name())
                    .chain(registry.methods().map(|m| m.name()))
                    .collect();
                Err(Failure::input(format!(
                    "no plugin called `{name}`{}; `oclab plugins` lists them",
                    oclab_core::suggest::did_you_mean(name, all)
                )))
            }
        }
    }
}

fn settings_table(title: &str, specs: &[SettingSpec]) {
    if specs.is_empty() {
        return;
    }
    println!("    {title}:");
    for s in specs {
        println!(
            "      {:<16} {:<22} default {:<10} {}",
            s.name,
            match s.min {
                Some(min) => format!("{} ≥ {min}", s.kind),
                None => s.kind.to_string(),
            },
            s.default.to_string(),
            s.help
        );
    }
}

fn describe_env(env: &dyn Environment, full: bool) {
    println!("  {:<22} {}", env.name(), env.summary());
    settings_table("options", &env.options());
    match env.build(&Settings::defaults(&env.options())) {
        Ok(built) => {
            println!("    params (`params = {{ name = value }}`, `learn = [names]`):");
            for p in &built.params {
                println!(
                    "      {:<16} {:<22} default {:<10} {}",
                    p.name, "float", p.default, p.help
                );
            }
            if full {
                let info = built.model.info();
                println!("    states:   [{}]", info.states.join(", "));
                println!("    controls: [{}]", info.controls.join(", "));
                println!(
                    "    defaults: x0 = {:?}, horizon = {}, dt = {}",
                    built.x0, built.horizon, built.dt
                );
            }
        }
        Err(e) => println!("    (cannot build with default options: {e})"),
    }
    println!();
}

fn describe_method(method: &dyn Method, full: bool) {
    println!("  {:<22} {}", method.name(), method.summary());
    settings_table("settings", &method.settings());
    if full {
        if method.needs_data() {
            println!("    needs: `[env.data]` (demonstrations or recorded trajectories)");
        }
        if method.needs_learned_params() {
            println!("    needs: `learn = [...]` on the env");
        }
        if !method.help().is_empty() {
            println!();
            for line in wrap(method.help(), 92) {
                println!("    {line}");
            }
        }
    }
    println!();
}

fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines = vec![String::new()];
    for word in text.split_whitespace() {
        let last = lines.last_mut().expect("non-empty");
        if !last.is_empty() && last.len() + word.len() + 1 > width {
            lines.push(word.to_string());
        } else {
            if !last.is_empty() {
                last.push(' ');
            }
            last.push_str(word);
        }
    }
    lines
}
