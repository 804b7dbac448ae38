# A skill-completion event retained in the event memory (paper, Sec. 3.4).
# Published on /skill_events when |predicted progress| of the active skill reaches its threshold, or --
# when the task enables it (successor_evidence) -- when a successor of the active skill is plainly under
# way although the active skill's own progress never reached its threshold (a recovered, missed event),
# or (revision_level) when a conditional skill's own progress, read on after its event, plainly shows the
# other outcome: the event is published again with the revised outcome and its window replaces the first.
# With the task's confirm_level, a discrete or conditional skill's window is retained at its threshold but
# the event is published (and the tracker moves on) once its progress confirms it; the header stamp and the
# window are then the retained ones, tick and progress the confirming tick's.

# Stamp of the terminal observation (the newest frame of the retained window).
std_msgs/Header header
string task
# The skill whose completion was detected, and its index in the task's vocabulary.
string skill
int32 skill_index
# +1 success; -1 failure (only conditional skills can fail).
int8 outcome
# The ended skill's predicted progress at the event, and its threshold (crossed unless trigger is
# TRIGGER_SUCCESSOR or TRIGGER_PLATEAU; under TRIGGER_REVISION at least revision_level, of the revised sign).
float32 progress
float32 threshold
# Tick index since the episode started at which the event was published (the terminal observation's,
# unless a confirmation was waited for).
uint64 tick
# Time span of the retained observation window (oldest frame of any modality .. terminal frame).
builtin_interfaces/Time window_start
builtin_interfaces/Time window_end
# Memory slot (0 = oldest) this window occupies after insertion, and the memory size after insertion.
uint32 memory_slot
uint32 memory_size
# The skill the tracker moves to after this event ("" when the task is complete).
string next_skill
# What fired the event: the paper's rule (the skill's own progress reached its threshold), the
# evidence of a successor skill or a stalled continuous skill (the tracker recovered from a missed
# event), or a conditional skill's outcome revised by its own later progress.
string TRIGGER_THRESHOLD = "threshold"
string TRIGGER_SUCCESSOR = "successor"
string TRIGGER_PLATEAU = "plateau"
string TRIGGER_REVISION = "revision"
string trigger
