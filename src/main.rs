use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = bodyfuse::cli::Cli::parse();
    match bodyfuse::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
