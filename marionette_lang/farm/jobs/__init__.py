"""The farm's work: a render's frames (`render`), a batch of takes solved (`solve`) and of scenes
compiled (`compile`). Each module makes the client's Tasks and holds the job a worker runs; a job
writes what the single command writes, and reports what it prints (`text`)."""
