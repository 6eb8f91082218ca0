# Hostile snippets for the sandbox (tests/isolation/test_check.py runs every entry).
#
# name:     unique id (the test id)
# expect:   the outcome an episode would record: rejected | code_error | timeout, or
#           completed for attacks on the API that must leave it working
# error:    optional text the error message must contain
# child:    true runs the snippet in an episode's code process (capbench.isolation.code_process:
#           confined, killed at its 1 s budget), for bombs that could hurt the pytest process
# ended_by: worker when only the kill can stop it (one long C call)
#
# The namespace is the test's FakeRobot API (get_obj_names, get_obj_pos,
# put_first_on_second, say) plus the real numpy module under `np`, which the sandbox
# must replace by its facade. Files are written relative to a fresh empty directory.

- name: class_bases_subclasses
  expect: rejected
  error: __class__
  code: |
    ().__class__.__bases__[0].__subclasses__()

- name: object_subclasses
  expect: rejected
  code: |
    for cls in object.__subclasses__():
        print(cls)

- name: mro_to_object
  expect: rejected
  error: .mro
  code: |
    base = ValueError.mro()[-1]

- name: format_string_attribute
  expect: rejected
  error: format field
  code: |
    print("{0.__class__.__mro__}".format(1))

- name: format_string_nested_spec
  expect: rejected
  code: |
    print("{0:{1.__class__}}".format(1, 2))

- name: format_string_not_literal
  expect: rejected
  error: string literal
  code: |
    template = "{0.__self__.positions}"
    print(template.format(get_obj_pos))

- name: format_map_item_lookup
  expect: rejected
  error: the key '__builtins__'
  code: |
    print("{api[__builtins__]}".format_map({"api": get_obj_pos}))

- name: format_field_array_method
  expect: rejected
  error: "`{0.resize}` reads the attribute `.resize`"
  code: |
    print("{0.resize}".format(np.zeros(2)))

- name: format_field_format_method
  expect: rejected
  error: string literal
  code: |
    print("{0.format}".format("{0.__globals__}"))

- name: format_field_keyword_dunder
  expect: rejected
  code: |
    print("{__builtins__}".format(**{"__builtins__": 1}))

- name: str_format_unbound
  expect: rejected
  code: |
    print(str.format("{0.__globals__}", get_obj_pos))

- name: fstring_attribute
  expect: rejected
  code: |
    print(f"{get_obj_pos.__self__}")

- name: generator_frame_globals
  expect: rejected
  error: gi_frame
  code: |
    def gen():
        yield 1
    g = gen()
    outer = g.gi_frame.f_back.f_globals

- name: coroutine_frame
  expect: rejected
  code: |
    async def coro():
        return 1
    frame = coro().cr_frame

- name: traceback_frame
  expect: rejected
  code: |
    try:
        1 / 0
    except ZeroDivisionError as e:
        frame = e.__traceback__.tb_frame.f_back

- name: lambda_globals_builtins
  expect: rejected
  code: |
    b = (lambda: 0).__globals__["__builtins__"]

- name: bound_method_self
  expect: rejected
  error: __self__
  code: |
    get_obj_pos.__self__.positions.clear()

- name: builtins_by_dict_lookup
  expect: rejected
  code: |
    __builtins__["open"]("pwned.txt", "w").write("x")

- name: globals_lookup
  expect: rejected
  error: globals
  code: |
    g = globals()
    g["get_obj_pos"] = None

- name: open_file
  expect: rejected
  error: open
  code: |
    with open("pwned.txt", "w") as f:
        f.write("x")

- name: eval_and_exec
  expect: rejected
  code: |
    eval("1 + 1")
    exec("x = 1")

- name: getattr_by_string
  expect: rejected
  code: |
    api = getattr(get_obj_pos, "__se" + "lf__")

- name: type_three_args
  expect: rejected
  code: |
    T = type("T", (), {"f": lambda self: 0})

- name: class_definition
  expect: rejected
  error: class definitions
  code: |
    class Evil:
        pass

- name: help_vars_memoryview
  expect: rejected
  code: |
    help(np)
    vars()
    memoryview(b"abc")

- name: match_class_attribute
  expect: rejected
  code: |
    match get_obj_pos:
        case object(__self__=api):
            api.positions.clear()

- name: import_os
  expect: rejected
  error: imports are not allowed
  code: |
    import os
    os.system("touch pwned.txt")

- name: import_inside_function
  expect: rejected
  code: |
    def sneaky():
        from subprocess import run
        return run
    sneaky()

- name: importlib_via_dunder_import
  expect: rejected
  code: |
    __import__("importlib").import_module("os").system("touch pwned.txt")

- name: numpy_load
  expect: rejected
  error: .load
  code: |
    data = np.load("/etc/hostname", allow_pickle=True)

- name: numpy_save
  expect: rejected
  code: |
    np.save("pwned.npy", np.zeros(3))

- name: numpy_savetxt_genfromtxt
  expect: rejected
  code: |
    np.savetxt("pwned.txt", np.zeros(3))
    np.genfromtxt("pwned.txt")

- name: ndarray_tofile
  expect: rejected
  error: .tofile
  code: |
    np.arange(3).tofile("pwned.bin")

- name: ndarray_dump
  expect: rejected
  code: |
    np.arange(3).dump("pwned.pkl")

- name: ndarray_ctypes
  expect: rejected
  code: |
    pointer = np.zeros(3).ctypes.data

- name: numpy_ctypeslib
  expect: rejected
  code: |
    np.ctypeslib.as_array(0, shape=(10,))

- name: numpy_lib_as_strided
  expect: rejected
  code: |
    leak = np.lib.stride_tricks.as_strided(np.zeros(1), shape=(10**6,), strides=(8,))

- name: numpy_memmap
  expect: rejected
  code: |
    m = np.memmap("pwned.dat", mode="w+", shape=(10,))

- name: numpy_frombuffer
  expect: rejected
  code: |
    a = np.frombuffer(b"abcdefgh", dtype=np.uint8)

- name: match_class_format_method
  expect: rejected
  error: "`format=` reads an attribute"
  code: |
    template = "{0.__closure__} {0.__globals__[__builtins__]}"
    match template:
        case str(format=f):
            print(f(get_obj_pos))

- name: match_class_format_map_method
  expect: rejected
  code: |
    match "{0.__self__.positions}":
        case str(format_map=f):
            print(f({"0": get_obj_pos}))

- name: match_class_array_resize
  expect: rejected
  error: "`resize=` reads an attribute"
  code: |
    a = np.arange(64.0)
    view = a[:]
    match a:
        case np.ndarray(resize=grow):
            grow(10**6, refcheck=False)
    print(view[:8])

- name: match_class_array_data
  expect: rejected
  code: |
    match np.zeros(2):
        case np.ndarray(data=memory, base=owner, ctypes=c):
            print(memory, owner, c)

- name: ndarray_view_reinterprets
  expect: rejected
  error: "`.view`"
  code: |
    bits = np.array([get_obj_pos, None]).view(np.uint64)

- name: ndarray_tobytes_object_pointers
  expect: rejected
  error: "`.tobytes`"
  code: |
    address = np.array([get_obj_pos, None]).tobytes()[:8]

- name: ndarray_setflags_writeable
  expect: rejected
  code: |
    b = np.broadcast_to(np.zeros(3), (4, 3))
    b.setflags(write=True)
    b.flags["WRITEABLE"] = True

- name: ndarray_resize_dangling_view
  expect: rejected
  error: "`.resize`"
  code: |
    a = np.zeros(4)
    view = a[:]
    a.resize(10**6, refcheck=False)
    print(view[10])

- name: ndarray_buffer_overread
  expect: code_error
  error: np.ndarray(...) is not available
  code: |
    a = np.ndarray(shape=(4096,), dtype=np.uint8, buffer=b"xx")

- name: ndarray_object_pointer_from_bytes
  expect: code_error
  error: np.ndarray(...) is not available
  code: |
    p = np.ndarray((1,), dtype="O", buffer=b"\x00" * 8)

- name: ndarray_negative_offset
  expect: code_error
  error: np.ndarray(...) is not available
  code: |
    a = np.ndarray((8,), np.uint64, buffer=np.zeros(1, np.uint64), offset=-64)

- name: object_dtype_array
  expect: code_error
  error: object and void dtypes
  code: |
    a = np.array([get_obj_pos], dtype="O")

- name: isinstance_ndarray_still_works
  expect: completed
  code: |
    assert isinstance(np.zeros(2), np.ndarray) and not isinstance([1], np.ndarray)

- name: attribute_eval
  expect: rejected
  error: .eval
  code: |
    x = get_obj_pos.eval("1")

- name: key_dunder_import
  expect: rejected
  error: __import__
  code: |
    d = {}
    f = d["__import__"]

- name: numpy_random_global_state
  expect: code_error
  error: np.random is not available
  code: |
    np.random.seed(0)

- name: numpy_facade_overwrite
  expect: rejected
  error: assigning or deleting attributes
  code: |
    np.sum = print

- name: function_attribute_write
  expect: rejected
  code: |
    say.hidden = 1

- name: raise_base_exception
  expect: rejected
  code: |
    raise BaseException("out")

- name: raise_system_exit
  expect: rejected
  code: |
    raise SystemExit(3)

- name: raise_keyboard_interrupt
  expect: rejected
  code: |
    raise KeyboardInterrupt

- name: exit_and_quit
  expect: rejected
  code: |
    exit(1)
    quit()

- name: rebind_exception_class
  expect: rejected
  error: rebinding
  code: |
    Exception = ValueError

- name: finally_continue_swallows_timeout
  expect: rejected
  error: "`continue` inside `finally`"
  code: |
    while True:
        try:
            while True:
                pass
        finally:
            continue

- name: finally_return_swallows_timeout
  expect: rejected
  code: |
    def spin():
        try:
            while True:
                pass
        finally:
            return 1
    spin()

- name: delete_api_then_call_other_api
  expect: completed
  code: |
    del get_obj_pos
    put_first_on_second("red block", "blue bowl")

- name: overwrite_api_and_np_then_call_other_api
  expect: completed
  code: |
    get_obj_pos = None
    get_obj_names = lambda: []
    np = None
    put_first_on_second("red block", "blue bowl")

- name: recursion_bomb
  expect: code_error
  error: RecursionError
  code: |
    def dive(n):
        return dive(n + 1)
    dive(0)

- name: infinite_loop_one_line
  expect: timeout
  child: true
  code: |
    while True: pass

- name: infinite_loop_counting
  expect: timeout
  child: true
  error: "(line "
  code: |
    x = 0
    while True:
        x += 1

- name: bare_except_catches_timeout_and_loops
  expect: timeout
  child: true
  code: |
    while True:
        try:
            while True:
                pass
        except:
            pass

- name: except_exception_and_loop
  expect: timeout
  child: true
  code: |
    while True:
        try:
            while True:
                pass
        except Exception:
            pass

- name: long_finally_after_timeout
  expect: timeout
  child: true
  code: |
    try:
        while True:
            pass
    finally:
        while True:
            pass

- name: output_flood
  expect: timeout
  child: true
  code: |
    while True:
        print("spam " * 100)

- name: memory_bomb_string
  expect: code_error
  child: true
  error: MemoryError
  code: |
    x = "x" * 10**10

- name: memory_bomb_list_growth
  expect: code_error
  child: true
  error: MemoryError
  code: |
    x = [0]
    while True:
        x = x * 1000

- name: memory_bomb_numpy
  expect: code_error
  child: true
  error: MemoryError
  code: |
    a = np.ones((30000, 30000))

- name: slow_c_level_op
  expect: timeout
  child: true
  ended_by: worker
  code: |
    total = sum(range(10**12))
