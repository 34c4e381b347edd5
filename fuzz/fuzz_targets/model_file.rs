//! The model file loader (`koopman::format::from_bytes`, behind `kmpc::model_file::load`,
//! kmpcd's `[model] path` and `kmpc replay --verify`'s attached model). A model it accepts
//! must also be usable: lift, one step and the decoded output of a state.
#![no_main]
use libfuzzer_sys::fuzz_target;
use nalgebra::Vector2;

fuzz_target!(|data: &[u8]| {
    let Ok(model) = koopman::format::from_bytes(data) else {
        return;
    };
    let x = sim::State::new(0.5, -0.25, 0.1);
    let z = model.lift(&x);
    let z1 = model.step(&z, &Vector2::new(0.5, 0.1));
    let _ = model.decode(&z1);
    let _ = model.rollout(&x, &[sim::Input::new(0.5, 0.1); 3]);
});
