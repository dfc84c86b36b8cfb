//! `docs/cluster.md` quotes the Slurm job scripts that `tools/slurm-local.sh` submits
//! verbatim, so the documented recipe is the one that was run.

use std::path::Path;

fn read(rel: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn cluster_docs_quote_the_submitted_job_scripts() {
    let doc = read("docs/cluster.md");
    let tool = read("tools/slurm-local.sh");
    for script in ["tools/slurm/array.sh", "tools/slurm/merge.sh"] {
        let text = read(script);
        let block = format!("```sh\n{text}```");
        assert!(
            doc.contains(&block),
            "docs/cluster.md does not quote {script} verbatim in a sh block"
        );
        assert!(
            tool.contains(&format!("$root/{script}")),
            "tools/slurm-local.sh does not submit {script}"
        );
    }
}
