"""Export: the network and the onboard chain to C99 and ONNX, with verification.

Modules
-------
csource : ``ExportError``, C literals and arrays, the C templates (``templates/``) and ``render``
flops : FLOPs counted from generated C source (``count_flops``)
c_model : network -> ``margnet_model.h/.c`` and ``margnet_selftest.c`` (``model_code``)
cbuild : writing, gcc builds, self-test, timing, object sizes (``compile_c``, ``run_selftest``,
    ``measure``, ``object_report``)
chain : filters + features + network chain -> ``margnet_filters.h/.c``, ``margnet_chain.h/.c``
    (``ChainSettings``, ``settings_for``, ``chain_code``)
verify : the C chain against Python (``ChainLib``, ``python_chain``, ``verify_chain``) and the
    timing harness (``bench_source``)
onnx : network -> ONNX graph, checked with onnxruntime
hybrid : the default estimator (``nn.hybrid.HybridEstimator``) -> ``margnet_hybrid.h/.c`` (+ ``margnet_filters``,
    and ``margnet_model`` for its CFNN part) (``hybrid_code``)
hybrid_verify : the C default estimator against Python (``HybridLib``, ``python_hybrid``, ``verify_hybrid``,
    ``hybrid_scenario``) and its timing harness
"""
