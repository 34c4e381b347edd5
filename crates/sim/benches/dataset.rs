//! Generation speed of the paper-sized data set (20,000 × 200 steps at 0.02 s).
use criterion::{Criterion, criterion_group, criterion_main};
use sim::{DatasetConfig, dataset};

fn bench(c: &mut Criterion) {
    let config = DatasetConfig::default();
    let mut group = c.benchmark_group("dataset");
    group.sample_size(10);
    group.bench_function("generate_paper_20000x200", |b| {
        b.iter(|| dataset::generate(&config, &|_| {}).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
