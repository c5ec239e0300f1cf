fn main() -> std::process::ExitCode {
    stickslip_server::main_entry()
}
